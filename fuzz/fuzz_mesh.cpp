// libFuzzer target: carpus::parseMesh (the in-memory entry point of readMesh) for one format,
// chosen at compile time by CARPUS_FUZZ_MESH_NAME (a file name whose extension picks the reader).
#include "carpus/surface/mesh_io.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  carpus::fuzz::expectCleanFailure([&] {
    const carpus::PolygonMesh mesh = carpus::parseMesh(carpus::fuzz::asView(data, size), CARPUS_FUZZ_MESH_NAME);
    // What a reader returns must satisfy what the writers and the polyhedron builder rely on,
    // except topology: every face index in range and every coordinate finite.
    const long long nv = static_cast<long long>(mesh.vertices.rows());
    for (const auto& f : mesh.faces)
      for (int v : f)
        if (v < 0 || v >= nv) {
          std::fprintf(stderr, "carpus fuzz: face index %d out of range [0, %lld)\n", v, nv);
          std::abort();
        }
    if (!mesh.vertices.allFinite()) {
      std::fprintf(stderr, "carpus fuzz: non-finite vertex returned\n");
      std::abort();
    }
  });
  return 0;
}

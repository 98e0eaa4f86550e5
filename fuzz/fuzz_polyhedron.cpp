// libFuzzer target: a generator polyhedron from OBJ text (the format of the bundled generators):
// parseMesh + Polyhedron::fromMesh, i.e. readPolyhedron without the file. The topology checks
// (manifold edges and vertices, orientation, degenerate faces) get arbitrary connectivity here.
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/polyhedron.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  carpus::fuzz::expectCleanFailure([&] {
    const carpus::PolygonMesh mesh = carpus::parseMesh(carpus::fuzz::asView(data, size), "fuzz.obj");
    const carpus::Polyhedron p = carpus::Polyhedron::fromMesh(mesh, "fuzz.obj");
    // Walk the half-edge structure once: every face loop closes and every twin is mutual.
    const auto& T = p.topology;
    for (int f = 0; f < T.nFaces(); ++f) {
      int h = T.faceHalfedge(f), n = 0;
      do {
        if (T.twin(h) >= 0 && T.twin(T.twin(h)) != h) std::abort();
        h = T.next(h);
        if (++n > T.nHalfedges()) std::abort();
      } while (h != T.faceHalfedge(f));
    }
    for (int v = 0; v < T.nVertices(); ++v) (void)T.outgoingHalfedges(v);
  });
  return 0;
}

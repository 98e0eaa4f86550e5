// libFuzzer target: carpus::parseSurface (the .surface file), then one evaluation of the surface
// read, so that a file that parses but builds an inconsistent surface is caught too.
#include "carpus/surface/surface_io.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  carpus::fuzz::expectCleanFailure([&] {
    const carpus::ManifoldSurface S = carpus::parseSurface(std::string(carpus::fuzz::asView(data, size)), "fuzz.surface");
    if (S.nQuads() > 0) (void)S.position(carpus::SurfacePoint{0, 0.5, 0.5});
  });
  return 0;
}

// libFuzzer target: carpus::parsePointCloudText, read as .xyz, .csv and .pts (the .pts count line).
#include "carpus/surface/point_cloud_io.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  for (const char* name : {"fuzz.xyz", "fuzz.csv", "fuzz.pts"})
    carpus::fuzz::expectCleanFailure([&] {
      const carpus::PointCloud c = carpus::parsePointCloudText(carpus::fuzz::asView(data, size), name);
      if (!c.points.allFinite() || !c.normals.allFinite()) std::abort();
      if (c.normals.rows() != 0 && c.normals.rows() != c.points.rows()) std::abort();
    });
  return 0;
}

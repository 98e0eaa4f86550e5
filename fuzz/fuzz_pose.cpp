// libFuzzer target: the pose file readers, chosen at compile time by CARPUS_FUZZ_POSE
// (1 carpus JSON, 2 CSV, 3 Motion file).
#include <sstream>

#include "carpus/kinematics/pose_io.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace carpus::kinematics;
  const std::string text(carpus::fuzz::asView(data, size));
  carpus::fuzz::expectCleanFailure([&] {
#if CARPUS_FUZZ_POSE == 1
    const PoseSeries s = parsePosesJson(text, "fuzz.json");
#elif CARPUS_FUZZ_POSE == 2
    std::istringstream in(text);
    const PoseSeries s = parsePosesCsv(in, "fuzz.csv");
#else
    std::istringstream in(text);
    PoseSeries s("neutral");
    const std::vector<RigidTransform> poses = parseMotionFile(in, "fuzz.dat");
    for (std::size_t b = 0; b < poses.size(); ++b) s.setPose(motionFileBones()[b], "p1", poses[b]);
#endif
    // Every pose stored was validated as rigid: writing it back must not throw.
    for (const std::string& bone : s.boneNames())
      for (const std::string& position : s.positionNames())
        if (s.hasPose(bone, position)) (void)s.pose(bone, position).inverse();
    std::ostringstream out;
    writePosesCsv(out, s);
  });
  return 0;
}

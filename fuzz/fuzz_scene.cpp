// libFuzzer target: the analysis scene description (carpus::analysis::parseScene), JSON. Paths in
// the scene resolve against a folder that does not exist, so every referenced bone surface, mesh or
// Motion file fails to open cleanly: this target exercises the structure of the description (names,
// pairs, thresholds, inline poses), not the file readers (they have their own targets).
#include "carpus/analysis/scene.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  carpus::fuzz::expectCleanFailure([&] {
    const carpus::analysis::Scene s = carpus::analysis::parseScene(
        std::string(carpus::fuzz::asView(data, size)), "fuzz.json", "/nonexistent-carpus-fuzz");
    s.validate();
  });
  return 0;
}

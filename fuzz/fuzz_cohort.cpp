// libFuzzer target: the cohort description (carpus::cohort::parseCohortJson), JSON. Paths resolve
// against a folder that does not exist; the reader does not open the subjects' files, so this
// exercises the structure (subjects, ids, bones, positions, settings) alone.
#include "carpus/cohort/cohort.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  carpus::fuzz::expectCleanFailure([&] {
    (void)carpus::cohort::parseCohortJson(std::string(carpus::fuzz::asView(data, size)), "fuzz.json",
                                          "/nonexistent-carpus-fuzz");
  });
  return 0;
}

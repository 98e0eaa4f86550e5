// Cohort throughput (issue #9): subjects per minute of runCohort on one machine for a small phantom
// cohort (CARPUS_BENCH_SUBJECTS subjects, default 4; bones sca, lun, cap; positions neutral, flex20,
// ext20; 0.3 mm contour spacing; the default fit (3 levels) and analysis resolution 8), with 1 and
// 2 threads (subjects in parallel). Setup (writing the phantom cohort: scans, generators, Motion
// files) is not timed; every iteration runs every subject from scratch (--force) and the summary
// (tables, shape statistics). Counters: subjects_per_minute (wall time), seconds_per_subject
// (summed per-subject work over the subjects).
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "carpus/surface/allocator.h"
#include "carpus/cohort/cohort.h"

using namespace carpus;

namespace {

struct BenchCohort {
  std::filesystem::path root;
  cohort::Cohort cohort;
};

const BenchCohort& benchCohort() {
  static const BenchCohort c = [] {
    BenchCohort b;
    b.root = std::filesystem::temp_directory_path() / "carpus-cohort-bench";
    std::filesystem::remove_all(b.root);
    cohort::PhantomCohortOptions o;
    const char* n = std::getenv("CARPUS_BENCH_SUBJECTS");
    o.subjects = n ? std::atoi(n) : 4;
    o.spacingMm = 0.3;
    b.cohort = cohort::readCohort(cohort::writePhantomCohort((b.root / "in").string(), o));
    return b;
  }();
  return c;
}

void BM_CohortSubjectsPerMinute(benchmark::State& state) {
  const BenchCohort& b = benchCohort();
  cohort::RunOptions o;
  o.threads = static_cast<int>(state.range(0));
  o.force = true;
  double work = 0, wall = 0;
  int subjects = 0;
  for (auto _ : state) {
    const cohort::CohortSummary s = cohort::runCohort(b.cohort, (b.root / "out").string(), o);
    if (s.failed > 0) state.SkipWithError("a subject failed");
    for (const auto& r : s.subjects) work += r.seconds;
    wall += s.seconds;
    subjects += static_cast<int>(s.subjects.size());
  }
  state.counters["subjects_per_minute"] = 60.0 * subjects / wall;
  state.counters["seconds_per_subject"] = work / subjects;
  state.counters["subjects"] = static_cast<double>(b.cohort.subjects.size());
}
BENCHMARK(BM_CohortSubjectsPerMinute)->Arg(1)->Arg(2)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1);

}  // namespace

// As the carpus tool does in main (apps/main.cpp): the allocator keeps freed memory (allocator.h),
// set before Google Benchmark's main runs.
[[maybe_unused]] static const bool kFreedMemoryRetained = carpus::retainFreedMemory();

BENCHMARK_MAIN();

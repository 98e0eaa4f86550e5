// The distance-and-contact stage of a full phantom wrist (issue #6 goal: under 1 s on 2 cores):
// 15 bones, 23 articulating pairs, 10 positions, ~10k samples per bone (tessellation resolution 8).
// Smooth bones: each phantom bone fitted to its CT-style neutral scan (0.3 mm contour spacing,
// 0.02 mm noise), posed by the phantom's true motion; mesh bones: the phantom's truth meshes
// (0.5 mm marching tetrahedra) in the same poses. Setup (scans, fits, indexes) is not timed.
// Counters: samples queried, samples within the 5 mm cut-off, per-(pair, position) time.
// Arguments: threads, and whether the distance maps are kept in the result (1: as `carpus analyze`
// and `carpus demo` do, for the map files and pictures; 0: each map is dropped after its pair).
#include <benchmark/benchmark.h>
#include <tbb/parallel_for.h>

#include <cstdlib>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include "carpus/analysis/batch.h"
#include "carpus/fit/fit.h"
#include "carpus/fit/wrist_phantom.h"
#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_io.h"

using namespace carpus;
namespace ca = carpus::analysis;

namespace {

kinematics::RigidTransform fromIsometry(const Eigen::Isometry3d& T) {
  kinematics::RigidTransform r;
  r.rotation = T.linear();
  r.translation = T.translation();
  return r;
}

ca::Scene wristScene(bool smooth) {
  const fit::WristPhantom w = fit::makeWristPhantom();
  const int nb = w.nBones(), np = w.nPositions();
  std::vector<std::optional<ca::Bone>> bones(static_cast<std::size_t>(nb));
  tbb::parallel_for(0, nb, [&](int b) {
    if (smooth) {
      // CARPUS_BENCH_CACHE=DIR: read the fitted bones from DIR/<bone>.surface when present, else
      // fit and write them there (repeated runs skip the fits; the timed stage is the same).
      const char* cache = std::getenv("CARPUS_BENCH_CACHE");
      const std::string cached = cache ? std::string(cache) + "/" + w.bones[b].name + ".surface" : std::string();
      if (cache) std::filesystem::create_directories(cache);
      if (cache && std::filesystem::exists(cached)) {
        bones[b] = ca::Bone::fromSurface(w.bones[b].name, readSurface(cached));
        return;
      }
      fit::CtOptions o;
      o.contourSpacing = 0.3;
      o.noiseSigma = 0.02;
      const auto scan = fit::sampleWristBone(w, b, 0, o);
      fit::FitOptions fo;
      fo.threads = 1;
      const auto f = fit::fitSurface(scan.points, Polyhedron::fromMesh(fit::phantomGenerator(w.bones[b].shape), "g"), fo);
      if (cache) writeSurface(cached, f.surface);
      bones[b] = ca::Bone::fromSurface(w.bones[b].name, f.surface);
    } else {
      bones[b] = ca::Bone::fromMesh(w.bones[b].name, fit::wristTruthMesh(w, b, 0, 0.5));
    }
  });
  ca::Scene s;
  for (auto& b : bones) s.bones.push_back(std::move(*b));
  for (int p = 0; p < np; ++p) {
    s.positions.push_back(w.positions[p].name);
    std::vector<kinematics::RigidTransform> poses;
    for (int b = 0; b < nb; ++b) poses.push_back(fromIsometry(w.positions[p].motion[b]));
    s.poses.push_back(poses);
  }
  s.pairs = w.articulations;
  s.targetArea = 10.0;
  return s;
}

const ca::Scene& scene(bool smooth) {
  static std::unique_ptr<ca::Scene> cache[2];
  auto& c = cache[smooth ? 1 : 0];
  if (!c) c = std::make_unique<ca::Scene>(wristScene(smooth));
  return *c;
}

void run(benchmark::State& state, bool smooth) {
  const ca::Scene& s = scene(smooth);
  ca::AnalysisOptions o;
  o.threads = static_cast<int>(state.range(0));
  o.keepMaps = state.range(1) != 0;
  ca::SceneAnalysis a;
  for (auto _ : state) {
    a = ca::analyzeScene(s, o);
    benchmark::DoNotOptimize(a.results.data());
  }
  long long samples = 0;
  for (const auto& b : s.bones) samples += b.samples().rows();
  state.counters["bones"] = static_cast<double>(s.bones.size());
  state.counters["pairs"] = static_cast<double>(a.pairs.size());
  state.counters["positions"] = static_cast<double>(s.positions.size());
  state.counters["samples_per_bone"] = static_cast<double>(samples) / static_cast<double>(s.bones.size());
  state.counters["queried"] = static_cast<double>(a.samples);
  state.counters["within_cutoff"] = static_cast<double>(a.nearSamples);
  state.counters["map_cpu_s"] = a.mapCpuSeconds;
  state.counters["contact_cpu_s"] = a.contactCpuSeconds;
  state.counters["target_cpu_s"] = a.targetCpuSeconds;
  state.counters["pair_cpu_s"] = a.closestPairCpuSeconds;
  double keptBytes = 0;
  for (const auto& r : a.results)
    if (r.map) keptBytes += static_cast<double>(r.map->bytes());
  state.counters["kept_map_MB"] = keptBytes / 1e6;
  state.counters["ms_per_pair_position"] = 1e3 * a.seconds / static_cast<double>(a.results.size());
}

void BM_WristJointSpaceSmooth(benchmark::State& state) { run(state, true); }
void BM_WristJointSpaceMesh(benchmark::State& state) { run(state, false); }

}  // namespace

BENCHMARK(BM_WristJointSpaceSmooth)
    ->Args({1, 0})
    ->Args({2, 0})
    ->Args({2, 1})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1)
    ->UseRealTime();
BENCHMARK(BM_WristJointSpaceMesh)->Args({1, 0})->Args({2, 0})->Args({2, 1})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK_MAIN();

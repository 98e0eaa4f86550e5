// Hierarchical fit (fit/fit.h), one thread, through all three levels, default robust scheme unless named.
//  - Real bones (../shared/data/manske-carpal, mesh vertices as data, skipped with a message when the
//    folder is absent): each with the phantom generator of its bone type: default options with surface
//    refinement 1 and 2, and denseScanOptions() (refinement 2).
//  - Phantom scaphoid (CT-style: 1 mm slices, 0.02 mm noise): seed vs robust scheme vs dense-scan options
//    (phantom generator, refinement 2 there), and how the time
//    grows with the number of points (contour spacing 0.4 .. 0.01 mm: about 1.7k .. 70k points).
// Every fit builds its surface topology (the cache of buildSurfaceTopology is emptied first) except in
// the topology_cached:1 runs, where the same generator and options were used before (a cohort, a pose
// series: the topology is then shared, manifold_surface.h).
// Counters: points, mean/max data-to-surface distance (mm), iterations and seconds per level.
#include <benchmark/benchmark.h>

#include <filesystem>
#include <map>
#include <optional>
#include <string>

#include "carpus/surface/allocator.h"
#include "carpus/fit/fit.h"
#include "carpus/fit/phantom.h"
#include "carpus/surface/manifold_surface.h"
#include "carpus/surface/mesh_io.h"

using namespace carpus;
using namespace carpus::fit;

namespace {

const std::string kData = std::string(CARPUS_SHARED_DATA_DIR) + "/manske-carpal/";

void forgetTopologies() {
  setSurfaceTopologyCacheCapacity(0);
  setSurfaceTopologyCacheCapacity(kSurfaceTopologyCacheCapacity);
}

void report(benchmark::State& state, const FitResult& r, Eigen::Index points) {
  state.counters["points"] = static_cast<double>(points);
  state.counters["mean_mm"] = r.final.meanMm;
  state.counters["max_mm"] = r.final.maxMm;
  for (const LevelReport& l : r.levels) {
    const std::string k = l.level == 0 ? "align" : "L" + std::to_string(l.level);
    state.counters[k + "_it"] = l.iterations;
    state.counters[k + "_s"] = l.seconds;
  }
  if (r.status != Status::Success) state.SetLabel(r.message);
}

const Polyhedron& generatorOf(const std::string& type) {
  static std::map<std::string, Polyhedron> cache;
  auto it = cache.find(type);
  if (it == cache.end())
    it = cache.emplace(type, readPolyhedron(std::string(CARPUS_SOURCE_DIR) + "/data/generators/" + type + ".obj")).first;
  return it->second;
}

void BM_FitRealBone(benchmark::State& state, const std::string& file, const std::string& type) {
  const std::string path = kData + file;
  if (!std::filesystem::exists(path)) {
    state.SkipWithError(("real bone data not found at " + path + " (../shared/data absent)").c_str());
    return;
  }
  const Eigen::MatrixX3d points = readMesh(path).vertices;
  FitOptions o = state.range(1) ? denseScanOptions() : FitOptions{};
  o.threads = 1;
  o.surface.levels = static_cast<int>(state.range(0));
  const bool cached = state.range(2) != 0;
  std::optional<FitResult> r;
  for (auto _ : state) {
    state.PauseTiming();
    forgetTopologies();
    if (cached) buildSurfaceTopology(generatorOf(type).topology, o.surface);
    state.ResumeTiming();
    r.emplace(fitSurface(points, generatorOf(type), o));
  }
  report(state, *r, points.rows());
}

void BM_FitPhantomScaphoid(benchmark::State& state, Scheme scheme, bool dense) {
  CtOptions ct;
  ct.noiseSigma = 0.02;
  ct.seed = 3;
  ct.contourSpacing = 1e-3 * static_cast<double>(state.range(0));  // micrometres in the argument
  const PhantomShape shape = makeShape("scaphoid");
  const CtSampling s = sampleCt(shape, ct);
  FitOptions o = dense ? denseScanOptions() : FitOptions{};
  o.threads = 1;
  o.scheme = scheme;
  std::optional<FitResult> r;
  for (auto _ : state) {
    state.PauseTiming();
    forgetTopologies();
    state.ResumeTiming();
    r.emplace(fitSurface(s.points, generatorOf("scaphoid"), o));
  }
  report(state, *r, s.points.rows());
  state.counters["floor_mm"] = s.noiseFloor;
}

}  // namespace

#define CARPUS_REAL(name, file, type)                                                                      \
  BENCHMARK_CAPTURE(BM_FitRealBone, name, std::string(file), std::string(type))                             \
      ->ArgNames({"refinement", "dense", "topology_cached"})->Args({1, 0, 0})->Args({2, 0, 0})->Args({2, 1, 0})  \
      ->Args({2, 1, 1})->Unit(benchmark::kMillisecond)->Iterations(1)
CARPUS_REAL(c1_scaphoid, "ControlSample1_R_Scaphoid_Mesh.vtk", "scaphoid");
CARPUS_REAL(c1_lunate, "ControlSample1_R_Lunate_Mesh.vtk", "lunate");
CARPUS_REAL(c1_capitate, "ControlSample1_R_Capitate_Mesh.vtk", "capitate");
CARPUS_REAL(c2_scaphoid, "ControlSample2_L_Scaphoid_Mesh.vtk", "scaphoid");
CARPUS_REAL(c2_lunate, "ControlSample2_L_Lunate_Mesh.vtk", "lunate");
CARPUS_REAL(c2_capitate, "ControlSample2_L_Capitate_Mesh.vtk", "capitate");
CARPUS_REAL(i1_scaphoid, "InjurySample1_R_Scaphoid_Mesh.vtk", "scaphoid");
CARPUS_REAL(i1_lunate, "InjurySample1_R_Lunate_Mesh.vtk", "lunate");
CARPUS_REAL(i1_capitate, "InjurySample1_R_Capitate_Mesh.vtk", "capitate");
// The generic genus-0 generator on the same bones, dense-scan preset only.
#define CARPUS_CAPSULE(name, file)                                                                          \
  BENCHMARK_CAPTURE(BM_FitRealBone, name, std::string(file), std::string("capsule"))                        \
      ->ArgNames({"refinement", "dense", "topology_cached"})->Args({2, 1, 0})->Args({2, 1, 1})                \
      ->Unit(benchmark::kMillisecond)->Iterations(1)
CARPUS_CAPSULE(c1_scaphoid_capsule, "ControlSample1_R_Scaphoid_Mesh.vtk");
CARPUS_CAPSULE(c1_lunate_capsule, "ControlSample1_R_Lunate_Mesh.vtk");
CARPUS_CAPSULE(c1_capitate_capsule, "ControlSample1_R_Capitate_Mesh.vtk");

BENCHMARK_CAPTURE(BM_FitPhantomScaphoid, robust, Scheme::Robust, false)
    ->ArgName("spacing_um")->Arg(400)->Arg(100)->Arg(30)->Arg(10)->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK_CAPTURE(BM_FitPhantomScaphoid, dense, Scheme::Robust, true)
    ->ArgName("spacing_um")->Arg(400)->Arg(100)->Arg(30)->Arg(10)->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK_CAPTURE(BM_FitPhantomScaphoid, seed, Scheme::Seed, false)
    ->ArgName("spacing_um")->Arg(100)->Unit(benchmark::kMillisecond)->Iterations(1);

// As the carpus tool does in main (apps/main.cpp): the allocator keeps freed memory (allocator.h),
// set before Google Benchmark's main runs.
[[maybe_unused]] static const bool kFreedMemoryRetained = carpus::retainFreedMemory();

BENCHMARK_MAIN();

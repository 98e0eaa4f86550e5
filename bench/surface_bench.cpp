// Evaluation throughput of the manifold surface on a ~500-quad manifold polyhedron, single thread:
// position only; position + first derivatives; + second derivatives. Setup is timed apart.
#include <benchmark/benchmark.h>

#include <random>

#include "bench_shapes.h"
#include "carpus/surface/manifold_surface.h"

using namespace carpus;

namespace {

const ManifoldSurface& surface() {
  // Ring of 8 voxels (genus 1, 32 faces) refined twice: 512 quads.
  static const ManifoldSurface S = [] {
    SurfaceOptions o;
    o.levels = 2;
    return ManifoldSurface::fromGenerator(test::poly(test::genus1Mesh()), o);
  }();
  return S;
}

const std::vector<SurfacePoint>& points() {
  static const std::vector<SurfacePoint> P = test::randomPoints(surface().nQuads(), 1 << 16, 42);
  return P;
}

// Building the default surface. Argument 0: the topology built every time (the topology cache off:
// subdivision, atlas, patch operators); 1: the topology taken from the cache (a generator whose
// connectivity was used before: only the positions are propagated).
void BM_BuildDefaultSurface(benchmark::State& state) {
  SurfaceOptions o;
  o.levels = 2;
  const Polyhedron P = test::poly(test::genus1Mesh());
  const bool cached = state.range(0) != 0;
  if (!cached) setSurfaceTopologyCacheCapacity(0);
  for (auto _ : state) benchmark::DoNotOptimize(ManifoldSurface::fromGenerator(P, o));
  setSurfaceTopologyCacheCapacity(kSurfaceTopologyCacheCapacity);
  state.counters["quads"] = surface().nQuads();
}

// One call of `eval` per iteration on the next random surface point; items are calls.
template <typename Eval>
void overPoints(benchmark::State& state, Eval eval) {
  const auto& P = points();
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(eval(P[i]));
    i = (i + 1) & (P.size() - 1);
  }
  state.SetItemsProcessed(state.iterations());
}

void BM_Position(benchmark::State& state) {
  const ManifoldSurface& S = surface();
  overPoints(state, [&](const SurfacePoint& p) { return S.position(p); });
  state.counters["quads"] = S.nQuads();
}

void BM_PositionFirstDerivatives(benchmark::State& state) {
  const ManifoldSurface& S = surface();
  overPoints(state, [&](const SurfacePoint& p) { return S.evaluate(p, 1); });
}

void BM_PositionSecondDerivatives(benchmark::State& state) {
  const ManifoldSurface& S = surface();
  overPoints(state, [&](const SurfacePoint& p) { return S.evaluate(p, 2); });
}

void BM_ControlPointWeights(benchmark::State& state) {
  const ManifoldSurface& S = surface();
  overPoints(state, [&](const SurfacePoint& p) { return S.controlPointWeights(p); });
}

// The fit's level-2 and level-1 rows: a surface point as a linear combination of the manifold
// polyhedron's (generator's) vertices.
void BM_ManifoldVertexWeights(benchmark::State& state) {
  const ManifoldSurface& S = surface();
  overPoints(state, [&](const SurfacePoint& p) { return S.manifoldVertexWeights(p); });
}

void BM_GeneratorVertexWeights(benchmark::State& state) {
  const ManifoldSurface& S = surface();
  overPoints(state, [&](const SurfacePoint& p) { return S.generatorVertexWeights(p); });
}

}  // namespace

BENCHMARK(BM_BuildDefaultSurface)->ArgName("topology_cached")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Position);
BENCHMARK(BM_PositionFirstDerivatives);
BENCHMARK(BM_PositionSecondDerivatives);
BENCHMARK(BM_ControlPointWeights);
BENCHMARK(BM_ManifoldVertexWeights);
BENCHMARK(BM_GeneratorVertexWeights);
BENCHMARK_MAIN();

// Smooth closest point vs the raw Embree mesh query, on the same surface and the same query set,
// in one process: (a) raw Embree closest point on the float tessellation (unbounded radius),
// (b) carpus smooth closest point, cold start (batch API: Morton order, finite radius from the
// previous answer), (c) carpus warm start from previous foot points (local), (c'') the same from the
// feet's models (FootModel: no evaluation at the seed), (c') the same seeds with the global
// certificate (closestPointsSeeded), (c-model) that from the models, (d) accuracy of (b), (c), (c''),
// (c') and (c-model)
// against a double-precision exhaustive reference (dense (quad, s, t) grid + Newton) on a subset.
// Queries: random points within +-2 mm of the surface, in random order (the batch API sorts them
// spatially itself); 1,000,000 or CARPUS_BENCH_QUERIES. Each run processes the whole set once (real
// time; 1-thread runs go through a one-thread task arena); counters give the mean Newton iterations
// of the winning region and the number of regions refined per query. First argument 0: the same cases
// on a real bone (control 1's capitate, fitted with the dense preset: 20,416 triangles), skipped with a
// message when ../shared/data is absent.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <map>
#include <memory>
#include <random>

#include "bench_shapes.h"
#include "carpus/surface/allocator.h"
#include "carpus/fit/fit.h"
#include "carpus/surface/closest_point.h"
#include "carpus/surface/mesh_io.h"

using namespace carpus;

// As the carpus tool does in main (apps/main.cpp, `carpus distance`): the allocator keeps freed
// memory, and its retained heap is advised for huge pages (allocator.h). The batch calls return a
// fresh vector of ~120-byte results per query (120 MB for 1M queries), which on a machine with slow
// page faults (9 us per 4 kB page here) otherwise costs 10-15% of the query phase.
[[maybe_unused]] static const bool kFreedMemoryRetained = carpus::retainFreedMemory();

namespace {

struct Setup {
  ManifoldSurface surface;
  std::unique_ptr<SurfaceQuery> query;
  // The same surface with the fit's settings for its levels' own projections: no index (local
  // refinement only) and the Newton tolerance 1e-10 of the size (fit.cpp, project()).
  std::unique_ptr<SurfaceQuery> fitQuery;
  Eigen::MatrixX3d X;            // queries
  Eigen::MatrixX3d Xmoved;       // the same queries moved by 0.05 mm (warm start input)
  std::vector<SurfacePoint> seeds;
  std::vector<FootModel> models;  // the same feet with the surface's model there (FootModel)
};

// Key 0: a real bone instead of the genus-1 shape (control 1's capitate from ../shared/data, fitted
// with the dense preset and its type generator: 20k triangles at the default resolution 4, the size of
// the 20k-triangle bone mesh); other keys: the genus-1 shape at that tessellation resolution.
const std::string kBoneFile = std::string(CARPUS_SHARED_DATA_DIR) + "/manske-carpal/ControlSample1_R_Capitate_Mesh.vtk";
// The bone's tessellation resolution: 4, or CARPUS_BENCH_BONE_RESOLUTION (1-16) for its scaling with
// the tessellation's size (resolution r: 1,280 r^2 triangles).
int boneResolution() {
  const char* e = std::getenv("CARPUS_BENCH_BONE_RESOLUTION");
  if (!e) return 4;
  const int r = std::atoi(e);
  if (r < 1 || r > 16) {
    std::fprintf(stderr, "CARPUS_BENCH_BONE_RESOLUTION must be 1-16, got '%s'\n", e);
    std::exit(2);
  }
  return r;
}
int resolutionOf(int key) { return key == 0 ? boneResolution() : key; }

ManifoldSurface surfaceOf(int key) {
  if (key == 0) {
    fit::FitOptions fo = fit::denseScanOptions();
    const fit::FitResult r = fit::fitSurface(readMesh(kBoneFile).vertices,
                                             readPolyhedron(std::string(CARPUS_SOURCE_DIR) + "/data/generators/capitate.obj"), fo);
    if (r.status != Status::Success) throw std::runtime_error("the capitate's fit failed: " + r.message);
    return r.surface;
  }
  SurfaceOptions o;
  o.levels = 2;
  return ManifoldSurface::fromGenerator(test::poly(test::genus1Mesh()), o);
}

Setup& setup(int key) {
  static std::map<int, std::unique_ptr<Setup>> cache;
  auto& s = cache[key];
  if (s) return *s;
  ManifoldSurface S = surfaceOf(key);
  SurfaceQueryOptions qo;
  qo.resolution = resolutionOf(key);
  auto Q = std::make_unique<SurfaceQuery>(S, qo);
  const int n = std::getenv("CARPUS_BENCH_QUERIES") ? std::atoi(std::getenv("CARPUS_BENCH_QUERIES")) : 1000000;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-2, 2);
  const auto sites = test::randomPoints(S.nQuads(), n, 3);
  Eigen::MatrixX3d X(n, 3), Y(n, 3);
  std::normal_distribution<double> g(0, 1);
  for (int i = 0; i < n; ++i) {
    X.row(i) = (S.position(sites[i]) + u(rng) * S.normal(sites[i])).transpose();
    Y.row(i) = X.row(i) + 0.05 * Eigen::RowVector3d(g(rng), g(rng), g(rng)).normalized();
  }
  SurfaceQueryOptions fo;
  fo.buildIndex = false;
  fo.tolerance = 1e-10;
  auto F = std::make_unique<SurfaceQuery>(S, fo);
  s = std::make_unique<Setup>(Setup{S, std::move(Q), std::move(F), X, Y, {}});
  const auto feet = s->query->closestPoints(X, 0, &s->models);
  for (const auto& f : feet) s->seeds.push_back(f.foot);
  return *s;
}

// The setup of the case's first argument, or nullptr (the case skipped with a message) when it is the
// real bone and ../shared/data is absent.
Setup* setupOrSkip(benchmark::State& state) {
  const int key = static_cast<int>(state.range(0));
  if (key == 0 && !std::filesystem::exists(kBoneFile)) {
    state.SkipWithError(("real bone data not found at " + kBoneFile + " (../shared/data absent)").c_str());
    return nullptr;
  }
  return &setup(key);
}

void BM_EmbreeMeshClosestPoint(benchmark::State& state) {
  Setup* sp = setupOrSkip(state);
  if (!sp) return;
  Setup& s = *sp;
  const Eigen::Index n = s.X.rows();
  for (auto _ : state)
    for (Eigen::Index i = 0; i < n; ++i) benchmark::DoNotOptimize(s.query->tessellationDistance(s.X.row(i).transpose()));
  state.SetItemsProcessed(state.iterations() * n);
  state.counters["triangles"] = s.query->tessellation().mesh.nFaces();
}

// Mean Newton iterations (second-order evaluations) of the winning region and regions refined.
// Also the fractions of queries whose winning region took at most 2 and exactly 3 iterations.
void countIterations(benchmark::State& state, const std::vector<ClosestPoint>& r) {
  double it = 0, regions = 0, upTo2 = 0, three = 0;
  for (const auto& c : r) {
    it += c.iterations;
    regions += c.candidates;
    upTo2 += c.iterations <= 2;
    three += c.iterations == 3;
  }
  const double n = static_cast<double>(r.size());
  state.counters["iterations"] = it / n;
  state.counters["regions"] = regions / n;
  state.counters["it_le2"] = upTo2 / n;
  state.counters["it_3"] = three / n;
}

void BM_SmoothClosestPointCold(benchmark::State& state) {
  Setup* sp = setupOrSkip(state);
  if (!sp) return;
  Setup& s = *sp;
  const int threads = static_cast<int>(state.range(1));
  std::vector<ClosestPoint> r;
  for (auto _ : state) {
    r = s.query->closestPoints(s.X, threads);
    benchmark::DoNotOptimize(r.data());
  }
  state.SetItemsProcessed(state.iterations() * s.X.rows());
  state.counters["triangles"] = s.query->tessellation().mesh.nFaces();
  state.counters["threads"] = threads;
  countIterations(state, r);
}

// The same queries with SurfaceQueryOptions::exact (every candidate that could beat the best is
// refined, no merging of near candidates): the cost of the exact global answer beside the default.
void BM_SmoothClosestPointColdExact(benchmark::State& state) {
  Setup* sp = setupOrSkip(state);
  if (!sp) return;
  Setup& s = *sp;
  const int threads = static_cast<int>(state.range(1));
  SurfaceQueryOptions qo;
  qo.resolution = resolutionOf(static_cast<int>(state.range(0)));
  qo.exact = true;
  const SurfaceQuery exact(s.surface, qo);
  std::vector<ClosestPoint> r;
  for (auto _ : state) {
    r = exact.closestPoints(s.X, threads);
    benchmark::DoNotOptimize(r.data());
  }
  state.SetItemsProcessed(state.iterations() * s.X.rows());
  state.counters["threads"] = threads;
  countIterations(state, r);
}

// (c) and (c''): the local warm start, from the bare feet or from their models.
template <typename Seed>
void runWarm(benchmark::State& state, const std::vector<Seed> Setup::*seeds, bool fitTolerance = false) {
  Setup* sp = setupOrSkip(state);
  if (!sp) return;
  Setup& s = *sp;
  const int threads = static_cast<int>(state.range(1));
  const SurfaceQuery& Q = fitTolerance ? *s.fitQuery : *s.query;
  std::vector<ClosestPoint> r;
  for (auto _ : state) {
    r = Q.closestPointsFrom(s.Xmoved, s.*seeds, threads);
    benchmark::DoNotOptimize(r.data());
  }
  state.SetItemsProcessed(state.iterations() * s.X.rows());
  state.counters["threads"] = threads;
  countIterations(state, r);
}

void BM_SmoothClosestPointWarm(benchmark::State& state) { runWarm(state, &Setup::seeds); }

// (c'') The same warm start from the feet's models (FootModel, kept by the cold queries that found
// them): the first Newton step needs no evaluation of the surface.
void BM_SmoothClosestPointWarmModel(benchmark::State& state) { runWarm(state, &Setup::models); }

// (c-chain) The warm start from models as a sequence of queries runs it (the registration's smooth ICP,
// kinematics/src/registration.cpp): each answer's model replaces its seed in the same vector, for the
// next step (the copy of the seeds is not timed).
void BM_SmoothClosestPointWarmModelChained(benchmark::State& state) {
  Setup* sp = setupOrSkip(state);
  if (!sp) return;
  Setup& s = *sp;
  const int threads = static_cast<int>(state.range(1));
  std::vector<FootModel> models;
  std::vector<ClosestPoint> r;
  for (auto _ : state) {
    state.PauseTiming();
    models = s.models;
    state.ResumeTiming();
    r = s.query->closestPointsFrom(s.Xmoved, models, threads, &models);
    benchmark::DoNotOptimize(r.data());
  }
  state.SetItemsProcessed(state.iterations() * s.X.rows());
  state.counters["threads"] = threads;
  countIterations(state, r);
}

// (c-fit) The same two warm starts with the settings of the fit's own projections between its solves
// (SurfaceQueryOptions::tolerance 1e-10 instead of 1e-12, no index): the last Newton step may be 100x
// longer, so fewer queries need a third evaluation; accuracy against (d) in BM_AccuracyAgainstExhaustive.
void BM_SmoothClosestPointWarmFitTolerance(benchmark::State& state) { runWarm(state, &Setup::seeds, true); }
void BM_SmoothClosestPointWarmModelFitTolerance(benchmark::State& state) { runWarm(state, &Setup::models, true); }

// (c') The warm start with the global certificate (closestPointsSeeded: the seed's region first,
// then the same candidate search as the cold query, bounded by the refined seed's distance), from the
// bare feet or (c-model) from their models.
template <typename Seed>
void runCertified(benchmark::State& state, const std::vector<Seed> Setup::*seeds) {
  Setup* sp = setupOrSkip(state);
  if (!sp) return;
  Setup& s = *sp;
  const int threads = static_cast<int>(state.range(1));
  std::vector<ClosestPoint> r;
  for (auto _ : state) {
    r = s.query->closestPointsSeeded(s.Xmoved, s.*seeds, threads);
    benchmark::DoNotOptimize(r.data());
  }
  state.SetItemsProcessed(state.iterations() * s.X.rows());
  state.counters["threads"] = threads;
  countIterations(state, r);
}

void BM_SmoothClosestPointWarmCertified(benchmark::State& state) { runCertified(state, &Setup::seeds); }
void BM_SmoothClosestPointWarmCertifiedModel(benchmark::State& state) { runCertified(state, &Setup::models); }

// Building the index (tessellation, error bounds, Embree BVH) of the 512-quad surface.
void BM_BuildIndex(benchmark::State& state) {
  Setup& s = setup(4);
  SurfaceQueryOptions qo;
  qo.resolution = static_cast<int>(state.range(0));
  for (auto _ : state) benchmark::DoNotOptimize(SurfaceQuery(s.surface, qo).tessellationError());
}

// Accuracy against the exhaustive double reference on 2,000 queries.
void BM_AccuracyAgainstExhaustive(benchmark::State& state) {
  Setup* sp = setupOrSkip(state);
  if (!sp) return;
  Setup& s = *sp;
  const ManifoldSurface& S = s.surface;
  const int n = 2000, grid = 10;
  std::vector<SurfacePoint> sites;
  for (int q = 0; q < S.nQuads(); ++q)
    for (int i = 0; i <= grid; ++i)
      for (int j = 0; j <= grid; ++j) sites.push_back({q, double(i) / grid, double(j) / grid});
  Eigen::MatrixX3d P(static_cast<Eigen::Index>(sites.size()), 3);
  for (std::size_t k = 0; k < sites.size(); ++k) P.row(static_cast<Eigen::Index>(k)) = S.position(sites[k]).transpose();
  double worstCold = 0, worstWarm = 0, worstWarmModel = 0, worstCertified = 0, worstCertifiedModel = 0;
  double worstFit = 0, worstFitModel = 0, worstExact = 0;
  SurfaceQueryOptions eo;
  eo.resolution = resolutionOf(static_cast<int>(state.range(0)));
  eo.exact = true;
  const SurfaceQuery exactQuery(S, eo);
  for (auto _ : state) {
    const auto cold = s.query->closestPoints(s.X.topRows(n), 1);
    const auto coldExact = exactQuery.closestPoints(s.X.topRows(n), 1);
    const std::vector<SurfacePoint> seeds(s.seeds.begin(), s.seeds.begin() + n);
    const auto warm = s.query->closestPointsFrom(s.Xmoved.topRows(n), seeds, 1);
    const std::vector<FootModel> models(s.models.begin(), s.models.begin() + n);
    const auto warmModel = s.query->closestPointsFrom(s.Xmoved.topRows(n), models, 1);
    const auto certified = s.query->closestPointsSeeded(s.Xmoved.topRows(n), seeds, 1);
    const auto certifiedModel = s.query->closestPointsSeeded(s.Xmoved.topRows(n), models, 1);
    const auto fit = s.fitQuery->closestPointsFrom(s.Xmoved.topRows(n), seeds, 1);
    const auto fitModel = s.fitQuery->closestPointsFrom(s.Xmoved.topRows(n), models, 1);
    for (int i = 0; i < n; ++i) {
      for (int pass = 0; pass < 2; ++pass) {
        const Eigen::Vector3d x = (pass == 0 ? s.X : s.Xmoved).row(i).transpose();
        const Eigen::VectorXd d = (P.rowwise() - x.transpose()).rowwise().norm();
        const double best = d.minCoeff();
        std::vector<Eigen::Index> bestOfQuad(S.nQuads(), -1);
        for (Eigen::Index k = 0; k < d.size(); ++k) {
          if (d[k] > best + 0.5) continue;
          Eigen::Index& b = bestOfQuad[sites[k].quad];
          if (b < 0 || d[k] < d[b]) b = k;
        }
        // Newton from each quad's nearest site within 0.5 mm of the nearest, and from every site within
        // 0.1 mm of it (where the distance is nearly flat, two minima can share a quad).
        double ref = 1e300;
        for (Eigen::Index k : bestOfQuad)
          if (k >= 0) ref = std::min(ref, s.query->closestPointFrom(x, sites[k]).distance);
        for (Eigen::Index k = 0; k < d.size(); ++k)
          if (d[k] <= best + 0.1) ref = std::min(ref, s.query->closestPointFrom(x, sites[k]).distance);
        if (pass == 0 && std::abs(cold[i].distance - ref) > 1e-6) std::fprintf(stderr, "cold %d: %.9g vs ref %.9g\n", i, cold[i].distance, ref);
        if (pass == 0) {
          worstCold = std::max(worstCold, std::abs(cold[i].distance - ref));
          worstExact = std::max(worstExact, std::abs(coldExact[i].distance - ref));
        }
        else {
          worstWarm = std::max(worstWarm, std::abs(warm[i].distance - ref));
          worstWarmModel = std::max(worstWarmModel, std::abs(warmModel[i].distance - ref));
          worstCertified = std::max(worstCertified, std::abs(certified[i].distance - ref));
          worstCertifiedModel = std::max(worstCertifiedModel, std::abs(certifiedModel[i].distance - ref));
          worstFit = std::max(worstFit, std::abs(fit[i].distance - ref));
          worstFitModel = std::max(worstFitModel, std::abs(fitModel[i].distance - ref));
        }
      }
    }
  }
  state.counters["max_err_cold_mm"] = worstCold;
  state.counters["max_err_cold_exact_mm"] = worstExact;
  state.counters["max_err_warm_mm"] = worstWarm;
  state.counters["max_err_warm_model_mm"] = worstWarmModel;
  state.counters["max_err_warm_certified_mm"] = worstCertified;
  state.counters["max_err_warm_certified_model_mm"] = worstCertifiedModel;
  state.counters["max_err_warm_fit_tolerance_mm"] = worstFit;
  state.counters["max_err_warm_model_fit_tolerance_mm"] = worstFitModel;
}

}  // namespace

BENCHMARK(BM_EmbreeMeshClosestPoint)->Arg(2)->Arg(4)->Arg(8)->Arg(0)->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SmoothClosestPointCold)->Args({2, 1})->Args({4, 1})->Args({8, 1})->Args({4, 2})->Args({0, 1})->Args({0, 2})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SmoothClosestPointColdExact)->Args({4, 1})->Args({0, 1})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SmoothClosestPointWarm)->Args({2, 1})->Args({4, 1})->Args({8, 1})->Args({4, 2})->Args({0, 1})->Args({0, 2})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SmoothClosestPointWarmModel)->Args({2, 1})->Args({4, 1})->Args({8, 1})->Args({4, 2})->Args({0, 1})->Args({0, 2})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SmoothClosestPointWarmModelChained)->Args({4, 1})->Args({4, 2})->Args({0, 1})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SmoothClosestPointWarmFitTolerance)->Args({4, 1})->Args({4, 2})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SmoothClosestPointWarmModelFitTolerance)->Args({4, 1})->Args({4, 2})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SmoothClosestPointWarmCertified)->Args({4, 1})->Args({4, 2})->Args({0, 1})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_SmoothClosestPointWarmCertifiedModel)->Args({4, 1})->Args({4, 2})->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(BM_BuildIndex)->Arg(3)->Arg(4)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_AccuracyAgainstExhaustive)->Arg(4)->Arg(0)->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK_MAIN();

// Registration of a 5,000-point bone scan to its reference surface, one thread (goal: < 50 ms from the
// principal-axes start). The bone: the default surface of an asymmetric 5-voxel generator (7 mm voxels,
// about 21 x 14 x 14 mm, 88 quads); the scan: area-uniform points on the smooth surface moved by 30 degrees
// and 8 mm, 0.02 mm Gaussian noise, 30% of the surface removed by a plane. Setup (surface, SurfaceQuery,
// scan) is not timed.
#include <benchmark/benchmark.h>

#include <Eigen/Dense>
#include <algorithm>
#include <random>

#include "bench_shapes.h"
#include "carpus/kinematics/registration.h"
#include "carpus/surface/closest_point.h"
#include "carpus/surface/tessellation.h"

using namespace carpus;
namespace ck = carpus::kinematics;

namespace {

struct Setup {
  ManifoldSurface surface;
  SurfaceQuery query;
  ck::RigidTransform truth;
  Eigen::MatrixX3d points;

  static ManifoldSurface bone() {
    PolygonMesh m = test::voxelSurface({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {0, 1, 0}, {1, 0, 1}}, 7.0);
    const Eigen::RowVector3d c = m.vertices.colwise().mean();
    m.vertices.rowwise() -= c;
    return ManifoldSurface::fromGenerator(test::poly(m));
  }

  Setup() : surface(bone()), query(surface) {
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(0, 1);
    std::normal_distribution<double> g(0, 1);
    const Eigen::Vector3d axis = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
    truth = ck::RigidTransform{ck::rotationFromAngleAxis(axis, ck::degToRad(30.0)), Eigen::Vector3d(8, 0, 0)};
    // Area-uniform samples of a fine tessellation, projected onto the smooth surface.
    const Tessellation fine = tessellate(surface, 12);
    const auto& V = fine.mesh.vertices;
    std::vector<double> cum;
    double total = 0;
    for (const auto& f : fine.mesh.faces) {
      total += 0.5 * (V.row(f[1]) - V.row(f[0])).cross(V.row(f[2]) - V.row(f[0])).norm();
      cum.push_back(total);
    }
    const int nAll = 7143;  // 70% kept: 5,000 points
    Eigen::MatrixX3d X(nAll, 3);
    for (int i = 0; i < nAll; ++i) {
      const auto& f = fine.mesh.faces[std::lower_bound(cum.begin(), cum.end(), u(rng) * total) - cum.begin()];
      double a = u(rng), b = u(rng);
      if (a + b > 1) {
        a = 1 - a;
        b = 1 - b;
      }
      X.row(i) = (1 - a - b) * V.row(f[0]) + a * V.row(f[1]) + b * V.row(f[2]);
    }
    const auto cps = query.closestPoints(X);
    for (int i = 0; i < nAll; ++i)
      X.row(i) = (truth.apply(cps[i].position) + 0.02 * Eigen::Vector3d(g(rng), g(rng), g(rng))).transpose();
    const Eigen::Vector3d dir = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
    const Eigen::VectorXd proj = X * dir;
    std::vector<int> order(nAll);
    for (int i = 0; i < nAll; ++i) order[i] = i;
    std::sort(order.begin(), order.end(), [&](int a, int b) { return proj[a] < proj[b]; });
    points.resize(5000, 3);
    std::vector<int> keep(order.begin(), order.begin() + 5000);
    std::sort(keep.begin(), keep.end());
    for (int i = 0; i < 5000; ++i) points.row(i) = X.row(keep[i]);
  }
};

const Setup& setup() {
  static const Setup s;
  return s;
}

void report(benchmark::State& state, const ck::RegistrationResult& r) {
  const Setup& s = setup();
  const double rotErr = ck::radToDeg(
      ck::RigidTransform{r.transform.rotation * s.truth.rotation.transpose(), Eigen::Vector3d::Zero()}.rotationAngle());
  state.counters["points"] = static_cast<double>(s.points.rows());
  state.counters["rot_err_deg"] = rotErr;
  state.counters["trans_err_mm"] = (r.transform.translation - s.truth.translation).norm();
  state.counters["rms_mm"] = r.rmsMm;
  state.counters["iterations"] = r.iterations;
  state.counters["coarse_iterations"] = r.coarseIterations;
  state.counters["global_queries"] = r.globalQueries;
  state.counters["starts"] = r.startsTried;
  state.counters["refined_starts"] = r.refinedStarts;
  state.counters["ambiguity"] = r.ambiguity;
}

void BM_RegisterPrincipalAxes(benchmark::State& state) {
  const Setup& s = setup();
  ck::RegistrationOptions o;
  o.threads = 1;
  ck::RegistrationResult r;
  for (auto _ : state) {
    r = ck::registerSurface(s.query, s.points, o);
    benchmark::DoNotOptimize(r.transform);
  }
  report(state, r);
}

// The same with the per-surface preprocessing (kd-tree, moments) done once, as for a motion series.
void BM_RegisterPrincipalAxesReusedReference(benchmark::State& state) {
  const Setup& s = setup();
  const ck::RegistrationReference reference(s.query);
  ck::RegistrationOptions o;
  o.threads = 1;
  ck::RegistrationResult r;
  for (auto _ : state) {
    r = ck::registerSurface(reference, s.points, o);
    benchmark::DoNotOptimize(r.transform);
  }
  report(state, r);
}

void BM_RegisterGivenPose(benchmark::State& state) {
  const Setup& s = setup();
  ck::RegistrationOptions o;
  o.threads = 1;
  // A nearby pose (e.g. the previous frame of a motion series): 3 degrees and 1 mm off.
  o.initialTransform = ck::RigidTransform{ck::rotationFromAngleAxis(Eigen::Vector3d(1, 2, 3), ck::degToRad(3.0)),
                                          Eigen::Vector3d(1, 0, 0)} * s.truth;
  ck::RegistrationResult r;
  for (auto _ : state) {
    r = ck::registerSurface(s.query, s.points, o);
    benchmark::DoNotOptimize(r.transform);
  }
  report(state, r);
}

}  // namespace

BENCHMARK(BM_RegisterPrincipalAxes)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RegisterPrincipalAxesReusedReference)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RegisterGivenPose)->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();

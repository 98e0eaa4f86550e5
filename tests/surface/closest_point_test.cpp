// Smooth closest point: analytic references (offsets along the normal), brute force over a dense
// (quad, s, t) grid refined by Newton, the Embree triangle bound, thread independence, ray casts.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cstdio>
#include <cstring>
#include <limits>
#include <random>
#include <string>

#include "carpus/surface/closest_point.h"
#include "evaluation_isa.h"
#include "surface/brute_force.h"
#include "surface/test_shapes.h"

using namespace carpus;
using namespace carpus::test;
using ::testing::HasSubstr;

namespace {

ManifoldSurface makeSurface(const PolygonMesh& m, int levels = 1) {
  SurfaceOptions o;
  o.levels = levels;
  return ManifoldSurface::fromGenerator(poly(m), o);
}

// One point per site, offset along the surface normal by u(rng) (drawn in the sites' order).
Eigen::MatrixX3d offsetAlongNormals(const ManifoldSurface& S, const std::vector<SurfacePoint>& sites,
                                    std::uniform_real_distribution<double>& u, std::mt19937& rng) {
  Eigen::MatrixX3d X(static_cast<Eigen::Index>(sites.size()), 3);
  for (std::size_t i = 0; i < sites.size(); ++i)
    X.row(static_cast<Eigen::Index>(i)) = (S.position(sites[i]) + u(rng) * S.normal(sites[i])).transpose();
  return X;
}

}  // namespace

TEST(ClosestPoint, PointsOnTheSurfaceGiveZero) {
  const ManifoldSurface S = makeSurface(genus2Mesh());
  const SurfaceQuery Q(S);
  for (const SurfacePoint& p : randomPoints(S.nQuads(), 500, 1)) {
    const Eigen::Vector3d y = S.position(p);
    const ClosestPoint c = Q.closestPoint(y);
    EXPECT_LT(c.distance, 1e-9);
    EXPECT_EQ(c.status, Status::Success);
    EXPECT_TRUE(std::isfinite(c.signedDistance));
    EXPECT_LT((c.position - y).norm(), 1e-9);
  }
}

TEST(ClosestPoint, OffsetsAlongTheNormalAreRecoveredExactly) {
  // x = S(p) + d n(p) has closest point S(p) at distance |d| when |d| is below the local radius of
  // curvature: an analytic reference on any surface, including near extraordinary vertices and in
  // saddles (the genus-2 voxel shape has both).
  for (const PolygonMesh& m : {genus2Mesh(), genus1Mesh(), tubeMesh()}) {
    const ManifoldSurface S = makeSurface(m);
    const SurfaceQuery Q(S);
    std::mt19937 rng(4);
    std::uniform_real_distribution<double> u(-1, 1);
    int tested = 0;
    for (const SurfacePoint& p : randomPoints(S.nQuads(), 1500, 2)) {
      const SurfaceGeometry g = S.geometry(p);
      const double kmax = std::max(std::abs(g.k1), std::abs(g.k2));
      const double d = 0.3 * u(rng) / std::max(kmax, 0.2);
      const Eigen::Vector3d x = g.position + d * g.normal;
      const ClosestPoint c = Q.closestPoint(x);
      // Another part of the surface may be closer (thin regions): then the found distance is smaller.
      if (c.distance < std::abs(d) - 1e-9) continue;
      ++tested;
      EXPECT_NEAR(c.distance, std::abs(d), 1e-9);
      EXPECT_NEAR(c.signedDistance, d, 1e-9);
      EXPECT_LT((c.position - g.position).norm(), 1e-7);
      EXPECT_LT((c.normal - S.normal(c.foot)).norm(), 1e-9);  // the normal is that of the foot point
    }
    EXPECT_GT(tested, 1200);
  }
  // Near extraordinary vertices explicitly: sample at manifold vertices of valence != 4.
  const ManifoldSurface S = makeSurface(genus2Mesh());
  const SurfaceQuery Q(S);
  int evs = 0;
  for (int v = 0; v < S.nCharts(); ++v) {
    const ChartInfo& info = S.atlas().chart(v);
    if (info.valence == 4) continue;
    ++evs;
    for (double r : {0.0, 0.01, 0.1}) {
      const SurfacePoint p = S.atlas().fromChart(v, Complex(r, 0.5 * r));
      const SurfaceGeometry g = S.geometry(p);
      const double d = 0.5 / std::max({std::abs(g.k1), std::abs(g.k2), 0.2});
      for (double sgn : {-1.0, 1.0}) {
        const ClosestPoint c = Q.closestPoint(g.position + sgn * d * g.normal);
        EXPECT_NEAR(c.signedDistance, sgn * d, 1e-9) << "valence " << info.valence;
      }
    }
  }
  EXPECT_GT(evs, 10);
}

TEST(ClosestPoint, MatchesBruteForceInABandAndStaysWithinTheTessellationBound) {
  for (const PolygonMesh& m : {genus1Mesh(), genus2Mesh()}) {
    const ManifoldSurface S = makeSurface(m);
    const SurfaceQuery Q(S);
    const BruteForce brute(Q, 12);
    // 10,000 random points within +-3 mm of the surface.
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> u(-3, 3);
    const auto sites = randomPoints(S.nQuads(), 10000, 12);
    const Eigen::MatrixX3d X = offsetAlongNormals(S, sites, u, rng);
    const std::vector<ClosestPoint> res = Q.closestPoints(X);
    double worst = 0, worstTess = 0;
    for (int i = 0; i < 10000; ++i) {
      const ClosestPoint ref = brute(X.row(i).transpose(), 1.0);
      worst = std::max(worst, std::abs(res[i].distance - ref.distance));
      const double dt = Q.tessellationDistance(X.row(i).transpose());
      worstTess = std::max(worstTess, res[i].distance - dt);
      ASSERT_LE(res[i].distance, ref.distance + 1e-9) << "point " << i;
    }
    EXPECT_LT(worst, 1e-9);
    EXPECT_LE(worstTess, Q.tessellationError());
  }
}

// closestPointSeeded (a certified global query that starts from a seed's basin, as the joint-space
// maps use it with the foot of a neighbouring sample) gives the exhaustive answer: seeds from the foot
// of a point 0.3 mm away (the warm foot then usually stands for its own tessellation triangle) and
// from an unrelated quad.
TEST(ClosestPoint, SeededQueriesMatchBruteForceFromNearAndFarSeeds) {
  for (const PolygonMesh& m : {genus1Mesh(), genus2Mesh()}) {
    const ManifoldSurface S = makeSurface(m);
    const SurfaceQuery Q(S);
    const BruteForce brute(Q, 12);
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> u(-3, 3);
    std::normal_distribution<double> g(0, 1);
    const int n = 3000;
    const auto sites = randomPoints(S.nQuads(), n, 13);
    double worstNear = 0, worstFar = 0;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d x = S.position(sites[i]) + u(rng) * S.normal(sites[i]);
      const Eigen::Vector3d neighbour = x + 0.3 * Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
      const SurfacePoint nearSeed = Q.closestPoint(neighbour).foot;
      const SurfacePoint farSeed = sites[(i * 7919 + 17) % n];
      const ClosestPoint ref = brute(x, 1.0);
      const ClosestPoint a = Q.closestPointSeeded(x, nearSeed), b = Q.closestPointSeeded(x, farSeed);
      ASSERT_LE(a.distance, ref.distance + 1e-9) << "point " << i;
      ASSERT_LE(b.distance, ref.distance + 1e-9) << "point " << i;
      worstNear = std::max(worstNear, std::abs(a.distance - ref.distance));
      worstFar = std::max(worstFar, std::abs(b.distance - ref.distance));
    }
    EXPECT_LT(worstNear, 1e-9);
    EXPECT_LT(worstFar, 1e-9);
  }
}

// The batch of certified seeded queries (the fit's end-of-level projections, seeded by the last
// iteration's feet): the exhaustive answer from near, far and missing seeds, the same on 1 and 2
// threads, and bad seeds named.
TEST(ClosestPoint, BatchSeededQueriesMatchBruteForceOnAnyThreadCount) {
  const ManifoldSurface S = makeSurface(genus2Mesh());
  const SurfaceQuery Q(S);
  const BruteForce brute(Q, 12);
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> u(-3, 3);
  std::normal_distribution<double> g(0, 1);
  const int n = 2000;
  const auto sites = randomPoints(S.nQuads(), n, 21);
  Eigen::MatrixX3d X(n, 3);
  std::vector<SurfacePoint> seeds(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d x = S.position(sites[i]) + u(rng) * S.normal(sites[i]);
    X.row(i) = x.transpose();
    if (i % 10 == 3) continue;  // no seed: the cold query
    seeds[i] = i % 10 == 7 ? sites[(i * 7919 + 17) % n]  // an unrelated quad
                           : Q.closestPoint(x + 0.3 * Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized()).foot;
  }
  const auto a = Q.closestPointsSeeded(X, seeds, 1), b = Q.closestPointsSeeded(X, seeds, 2);
  double worst = 0;
  for (int i = 0; i < n; ++i) {
    const ClosestPoint ref = brute(X.row(i).transpose(), 1.0);
    ASSERT_LE(a[i].distance, ref.distance + 1e-9) << "point " << i;
    worst = std::max(worst, std::abs(a[i].distance - ref.distance));
    ASSERT_EQ(a[i].distance, b[i].distance) << "point " << i;
    ASSERT_EQ(a[i].foot.quad, b[i].foot.quad) << "point " << i;
    ASSERT_EQ(a[i].foot.s, b[i].foot.s) << "point " << i;
    ASSERT_EQ(a[i].foot.t, b[i].foot.t) << "point " << i;
  }
  EXPECT_LT(worst, 1e-9);

  EXPECT_THAT([&] { Q.closestPointsSeeded(X, std::vector<SurfacePoint>(n - 1)); },
              testing::ThrowsMessage<InvalidInput>(HasSubstr("1999 seeds for 2000 points")));
  std::vector<SurfacePoint> bad = seeds;
  bad[42] = SurfacePoint{S.nQuads() + 5, 0.5, 0.5};
  EXPECT_THAT([&] { Q.closestPointsSeeded(X, bad); }, testing::ThrowsMessage<InvalidInput>(HasSubstr("seed 42 names quad")));
  Eigen::MatrixX3d Y = X;
  Y(11, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT([&] { Q.closestPointsSeeded(Y, seeds); },
              testing::ThrowsMessage<InvalidInput>(HasSubstr("query point 11 has a non-finite coordinate")));
}

TEST(ClosestPoint, CentreOfANearSphereAndFarPoints) {
  const ManifoldSurface S = makeSurface(cubeMesh(), 2);
  const SurfaceQuery Q(S);
  const BruteForce brute(Q, 16);
  const Eigen::Vector3d centre = S.manifoldPositions().colwise().mean();
  const ClosestPoint c = Q.closestPoint(centre);
  const ClosestPoint ref = brute(centre, 1e-3);
  EXPECT_NEAR(c.distance, ref.distance, 1e-9);
  EXPECT_LT(c.signedDistance, 0);  // inside
  EXPECT_GT(c.candidates, 1);      // many regions at almost the same distance
  const double size = (S.manifoldPositions().colwise().maxCoeff() - S.manifoldPositions().colwise().minCoeff()).norm();
  for (const Eigen::Vector3d dir : {Eigen::Vector3d(1, 0.3, -0.2), Eigen::Vector3d(-0.1, 1, 0.7)}) {
    const Eigen::Vector3d x = centre + 1000 * size * dir.normalized();
    const ClosestPoint f = Q.closestPoint(x);
    const ClosestPoint fr = brute(x, 1e-3 * size);
    EXPECT_NEAR(f.distance, fr.distance, 1e-9 * f.distance);
    EXPECT_GT(f.signedDistance, 0);
  }
}

TEST(ClosestPoint, ThreadCountIndependenceAndWarmStart) {
  const ManifoldSurface S = makeSurface(genus2Mesh());
  const SurfaceQuery Q(S);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-2, 2);
  const auto sites = randomPoints(S.nQuads(), 5000, 8);
  const Eigen::MatrixX3d X = offsetAlongNormals(S, sites, u, rng);
  const auto a = Q.closestPoints(X, 1), b = Q.closestPoints(X, 2);
  for (int i = 0; i < 5000; ++i) {
    ASSERT_EQ(a[i].distance, b[i].distance);
    ASSERT_EQ(a[i].foot.quad, b[i].foot.quad);
    ASSERT_EQ(a[i].foot.s, b[i].foot.s);
  }
  // Warm start from the answer of slightly moved points converges to the same global answer.
  std::vector<SurfacePoint> seeds;
  for (const auto& r : a) seeds.push_back(r.foot);
  const Eigen::MatrixX3d Y = X.array() + 0.01;
  const auto warm = Q.closestPointsFrom(Y, seeds, 2);
  const auto cold = Q.closestPoints(Y, 2);
  int same = 0;
  for (int i = 0; i < 5000; ++i) same += std::abs(warm[i].distance - cold[i].distance) < 1e-9;
  EXPECT_GT(same, 4950);
}

TEST(ClosestPoint, FootIsStationaryPositionIsOnTheSurfaceAndBatchEqualsSingle) {
  // Independent of any reference: the residual is normal to the surface at the foot, the reported
  // position is S(foot), a second refinement from the foot does not move it, and the batch (Morton
  // order, radius from the previous answer) gives the single-query answers.
  for (const PolygonMesh& m : {genus2Mesh(), tubeMesh()}) {
    const ManifoldSurface S = makeSurface(m);
    const SurfaceQuery Q(S);
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> u(-2, 2);
    const int n = 2000;
    const auto sites = randomPoints(S.nQuads(), n, 4);
    const Eigen::MatrixX3d X = offsetAlongNormals(S, sites, u, rng);
    const auto batch = Q.closestPoints(X, 1);
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d x = X.row(i).transpose();
      const ClosestPoint& c = batch[i];
      const ClosestPoint single = Q.closestPoint(x);
      ASSERT_NEAR(c.distance, single.distance, 1e-12) << "point " << i;
      EXPECT_LT((c.position - S.position(c.foot)).norm(), 1e-10) << "point " << i;
      EXPECT_LT((S.normal(c.foot) - c.normal).norm(), 1e-7) << "point " << i;
      if (!c.onBoundary && c.distance > 1e-6) {
        const SurfaceJet J = S.evaluateInChart(c.foot, ManifoldSurface::nearestCorner(c.foot), 1);
        const Eigen::Vector3d r = (x - c.position) / c.distance;
        EXPECT_LT(std::abs(J.du.normalized().dot(r)), 1e-9) << "point " << i;
        EXPECT_LT(std::abs(J.dv.normalized().dot(r)), 1e-9) << "point " << i;
      }
      const ClosestPoint again = Q.closestPointFrom(x, c.foot);
      EXPECT_LT((again.position - c.position).norm(), 1e-8) << "point " << i;
      EXPECT_NEAR(again.distance, c.distance, 1e-12) << "point " << i;
    }
  }
}

TEST(ClosestPoint, RejectsNonFinitePointsNamingTheIndex) {
  const SurfaceQuery Q(makeSurface(cubeMesh()));
  Eigen::MatrixX3d X = Eigen::MatrixX3d::Zero(10, 3);
  X(7, 2) = std::numeric_limits<double>::quiet_NaN();
  try {
    Q.closestPoints(X);
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_THAT(e.what(), HasSubstr("query point 7 has a non-finite coordinate"));
  }
  EXPECT_THROW(Q.closestPoint(Eigen::Vector3d(0, std::numeric_limits<double>::infinity(), 0)), InvalidInput);
  // Finite points whose squared distances would overflow: named too, instead of an infinite distance.
  // Up to the limit the distance is finite and exact to rounding (the cube's surface lies within 1 mm of 0).
  const ClosestPoint atLimit = Q.closestPoint(Eigen::Vector3d(kMaxQueryCoordinate, 0, 0));
  EXPECT_EQ(atLimit.status, Status::Success);
  EXPECT_NEAR(atLimit.distance / kMaxQueryCoordinate, 1.0, 1e-12);
  X(7, 2) = -1e151;
  EXPECT_THAT([&] { Q.closestPoints(X); },
              testing::ThrowsMessage<InvalidInput>(HasSubstr("query point 7 (0, 0, -1e+151) has a coordinate beyond 1e150 mm")));
  EXPECT_THAT([&] { Q.closestPointFrom(Eigen::Vector3d(3e200, 0, 0), SurfacePoint{0, 0.5, 0.5}); },
              testing::ThrowsMessage<InvalidInput>(HasSubstr("beyond 1e150 mm")));
  EXPECT_THAT([&] { Q.intersect(Eigen::Vector3d(0, 2e150, 0), Eigen::Vector3d(0, -1, 0)); },
              testing::ThrowsMessage<InvalidInput>(HasSubstr("ray cast: origin (0, 2e+150, 0) has a coordinate beyond 1e150 mm")));
  EXPECT_THAT([&] { Q.intersect(Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0, std::nan(""), 1)); },
              testing::ThrowsMessage<InvalidInput>(HasSubstr("ray cast: direction (0, nan, 1) has a non-finite coordinate")));
}

TEST(ClosestPoint, RayCastRefinedOnTheSmoothSurface) {
  const ManifoldSurface S = makeSurface(genus1Mesh());
  const SurfaceQuery Q(S);
  int hits = 0;
  for (const SurfacePoint& p : randomPoints(S.nQuads(), 300, 6)) {
    const SurfaceGeometry g = S.geometry(p);
    const Eigen::Vector3d origin = g.position + 0.5 * g.normal;
    const RayHit h = Q.intersect(origin, -g.normal);
    ASSERT_TRUE(h.hit);
    if (std::abs(h.t - 0.5) > 1e-6) continue;  // another sheet in front (not expected at 0.5 mm)
    ++hits;
    EXPECT_NEAR(h.t, 0.5, 1e-9);
    EXPECT_LT((h.position - g.position).norm(), 1e-8);
    EXPECT_LT((S.position(h.foot) - (origin - h.t * g.normal)).norm(), 1e-9);
  }
  EXPECT_GT(hits, 290);
  // A ray pointing away misses.
  const Eigen::Vector3d far(1e4, 1e4, 1e4);
  EXPECT_FALSE(Q.intersect(far, Eigen::Vector3d(1, 1, 1)).hit);
}

TEST(ClosestPoint, OpenBoundaryFeet) {
  // Points beyond the open end of a tube project onto its boundary curve.
  const ManifoldSurface S = makeSurface(tubeMesh());
  const SurfaceQuery Q(S);
  const double zmax = Q.tessellation().mesh.vertices.col(2).maxCoeff();
  const ClosestPoint c = Q.closestPoint(Eigen::Vector3d(12, 0, zmax + 5));
  EXPECT_TRUE(c.onBoundary);
  EXPECT_EQ(c.status, Status::Success);
  EXPECT_NEAR(c.position.z(), zmax, 0.5);
}

// The cut-off test: mayBeWithin(x, r) is false only when the exact distance exceeds r (a
// certificate), and it is false for points clearly beyond r (the test is not vacuous): on a genus-2
// surface, points in a band of +-4 mm, radii 0.5-3 mm.
TEST(ClosestPoint, MayBeWithinIsACertifiedCutOffTest) {
  const ManifoldSurface S = makeSurface(genus2Mesh());
  const SurfaceQuery Q(S);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-4, 4), radius(0.5, 3);
  const auto sites = randomPoints(S.nQuads(), 4000, 12);
  const double slack = 2 * Q.tessellationError() + 1e-9;
  int provenFar = 0, clearlyFar = 0, near = 0;
  for (int i = 0; i < 4000; ++i) {
    const Eigen::Vector3d x = S.position(sites[i]) + u(rng) * S.normal(sites[i]);
    const double r = radius(rng);
    const double d = Q.closestPoint(x).distance;
    const bool may = Q.mayBeWithin(x, r);
    if (d <= r) {
      ++near;
      ASSERT_TRUE(may) << "point " << i << " at " << d << " mm, radius " << r;
    }
    if (!may) ++provenFar;
    if (d > r + slack) {
      ++clearlyFar;
      EXPECT_FALSE(may) << "point " << i << " at " << d << " mm, radius " << r;
    }
  }
  EXPECT_GT(near, 500);
  EXPECT_GT(clearlyFar, 500);
  EXPECT_GE(provenFar, clearlyFar);
  EXPECT_TRUE(Q.mayBeWithin(S.position(sites[0]), 0.0));  // on the surface
  EXPECT_FALSE(Q.mayBeWithin(S.position(sites[0]) + 100 * S.normal(sites[0]), 10.0));
  EXPECT_THAT([&] { (void)Q.mayBeWithin(Eigen::Vector3d(0, NAN, 0), 1.0); },
              ::testing::ThrowsMessage<InvalidInput>(HasSubstr("non-finite")));
}

// FootModel: the surface's second-order model at a foot, kept by one query to seed the next warm
// query without an evaluation at the seed. The model is the jet of the foot's chart (checked against
// the surface's own evaluation there), and warm queries from models give the answers of warm queries
// from the bare feet, over a chain of moves (as the registration's ICP steps use them) and on any
// thread count.
TEST(ClosestPoint, FootModelsAreTheSurfaceJetAndSeedWarmQueriesToTheSameAnswers) {
  const ManifoldSurface S = makeSurface(genus2Mesh());
  const SurfaceQuery Q(S);
  const ChartAtlas& atlas = S.atlas();
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> u(-2, 2);
  std::normal_distribution<double> g(0, 1);
  const int n = 4000;
  const auto sites = randomPoints(S.nQuads(), n, 9);
  const Eigen::MatrixX3d X = offsetAlongNormals(S, sites, u, rng);
  std::vector<FootModel> models;
  const auto cold = Q.closestPoints(X, 2, &models);
  ASSERT_EQ(models.size(), static_cast<std::size_t>(n));
  EXPECT_EQ(cold.size(), Q.closestPoints(X, 1).size());
  int withModel = 0;
  double worstPos = 0, worstD1 = 0, worstD2 = 0;
  for (int i = 0; i < n; ++i) {
    const FootModel& m = models[i];
    EXPECT_EQ(m.foot.quad, cold[i].foot.quad);
    EXPECT_EQ(m.foot.s, cold[i].foot.s);
    if (!m.hasModel()) continue;
    ++withModel;
    int corner = -1;
    for (int k = 0; k < 4; ++k)
      if (atlas.corner(m.foot.quad, k).vertex == m.chart) corner = k;
    ASSERT_GE(corner, 0) << "row " << i;
    // The model's chart coordinate is the foot's, and its jet that chart's evaluation there.
    const Complex w = atlas.toChart(m.foot, corner);
    EXPECT_NEAR(w.real(), m.w[0], 1e-9);
    EXPECT_NEAR(w.imag(), m.w[1], 1e-9);
    const SurfaceJet J = S.evaluateInChart(m.foot, corner, 2);
    const double scale = J.du.norm() + J.dv.norm();
    worstPos = std::max(worstPos, (m.position - J.position).norm());
    worstD1 = std::max({worstD1, (m.du - J.du).norm() / scale, (m.dv - J.dv).norm() / scale});
    worstD2 = std::max({worstD2, (m.duu - J.duu).norm() / scale, (m.duv - J.duv).norm() / scale,
                        (m.dvv - J.dvv).norm() / scale});
  }
  std::printf("models %d of %d; position %.2e mm, tangents %.2e, second derivatives %.2e (relative)\n", withModel, n,
              worstPos, worstD1, worstD2);
  EXPECT_GT(withModel, 0.99 * n);  // the converged cold answers leave a model
  EXPECT_LT(worstPos, 1e-10);      // the foot's position (mm)
  EXPECT_LT(worstD1, 1e-6);        // tangents, from the last step's model (relative)
  EXPECT_LT(worstD2, 1e-3);        // second derivatives of the last evaluation, a step away

  // A chain of five moves of 0.05 mm: from models (each answer's model seeds the next) and from the
  // bare feet, the same answers.
  std::vector<SurfacePoint> feet;
  for (const auto& c : cold) feet.push_back(c.foot);
  Eigen::MatrixX3d Y = X;
  double worst = 0, worstFoot = 0, worstGlobal = 0;
  for (int step = 0; step < 5; ++step) {
    for (int i = 0; i < n; ++i) Y.row(i) += 0.05 * Eigen::RowVector3d(g(rng), g(rng), g(rng)).normalized();
    const auto fromFeet = Q.closestPointsFrom(Y, feet, 1);
    const auto fromModels = Q.closestPointsFrom(Y, models, step % 2 + 1, &models);
    const auto global = Q.closestPoints(Y, 2);
    for (int i = 0; i < n; ++i) {
      ASSERT_EQ(fromModels[i].status, Status::Success) << "row " << i;
      worst = std::max(worst, std::abs(fromModels[i].distance - fromFeet[i].distance));
      worstFoot = std::max(worstFoot, (fromModels[i].position - fromFeet[i].position).norm());
      if (std::abs(fromFeet[i].distance - global[i].distance) < 1e-9)
        worstGlobal = std::max(worstGlobal, std::abs(fromModels[i].distance - global[i].distance));
      feet[i] = fromFeet[i].foot;
    }
  }
  std::printf("five moves: models against feet %.2e mm (feet %.2e mm apart), against the global answer %.2e mm\n",
              worst, worstFoot, worstGlobal);
  EXPECT_LT(worst, 1e-10);
  EXPECT_LT(worstFoot, 1e-8);  // both stop within the Newton tolerance of the same foot
  EXPECT_LT(worstGlobal, 1e-9);
}

// A model is a start, not an answer: a model of a different point (here another row's) is still
// refined to the exact foot, and the answer for an unmoved point is its own foot again.
TEST(ClosestPoint, FootModelsOfOtherPointsOnlyCostIterations) {
  const ManifoldSurface S = makeSurface(genus1Mesh());
  const SurfaceQuery Q(S);
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  const int n = 1000;
  const auto sites = randomPoints(S.nQuads(), n, 5);
  const Eigen::MatrixX3d X = offsetAlongNormals(S, sites, u, rng);
  std::vector<FootModel> models;
  const auto cold = Q.closestPoints(X, 1, &models);
  int compared = 0;
  for (int i = 0; i < n; ++i) {
    // The same point from its own model: the same foot, after one exact evaluation.
    const ClosestPoint again = Q.closestPointFrom(X.row(i).transpose(), models[i]);
    EXPECT_NEAR(again.distance, cold[i].distance, 1e-12) << "row " << i;
    // Another row's model with this row's foot: wrong derivatives, the same answer as the bare foot.
    FootModel wrong = models[(i + 1) % n];
    if (!wrong.hasModel() || !models[i].hasModel()) continue;
    wrong.foot = models[i].foot;
    wrong.chart = models[i].chart;
    wrong.w = models[i].w;
    const ClosestPoint a = Q.closestPointFrom(X.row(i).transpose(), wrong);
    const ClosestPoint b = Q.closestPointFrom(X.row(i).transpose(), models[i].foot);
    if (a.status == Status::Success && b.status == Status::Success &&
        (a.position - b.position).norm() < 1e-6) {  // the same basin
      EXPECT_NEAR(a.distance, b.distance, 1e-10) << "row " << i;
      ++compared;
    }
  }
  EXPECT_GT(compared, 0.9 * n);
}

// The certified seeded query from a neighbour's model (as the joint-space maps chain their samples):
// the global answer of the bare-foot seeded query and of the cold query, a model of that answer,
// and the cut-off's nullopt leaving the caller's model as it was.
TEST(ClosestPoint, CertifiedQueriesSeededFromNeighbourModelsGiveTheGlobalAnswer) {
  const ManifoldSurface S = makeSurface(genus1Mesh());
  const SurfaceQuery Q(S);
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> u(0.3, 3.0);
  std::normal_distribution<double> g(0, 1);
  const int n = 600;
  const auto sites = randomPoints(S.nQuads(), n, 8);
  Eigen::MatrixX3d X(n, 3), Y(n, 3);
  for (int i = 0; i < n; ++i) {
    X.row(i) = (S.position(sites[i]) + u(rng) * S.normal(sites[i])).transpose();
    // The neighbour: 0.4 mm away in a random direction.
    Y.row(i) = X.row(i) + 0.4 * Eigen::RowVector3d(g(rng), g(rng), g(rng)).normalized();
  }
  std::vector<FootModel> models;
  const auto atX = Q.closestPoints(X, 1, &models);
  int withModel = 0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d y = Y.row(i).transpose();
    withModel += models[i].hasModel();
    FootModel out;
    const auto fromModel = Q.closestPointSeeded(y, models[i], 10.0, &out);
    const auto fromFoot = Q.closestPointSeeded(y, atX[i].foot, 10.0);
    const ClosestPoint cold = Q.closestPoint(y);
    ASSERT_TRUE(fromModel && fromFoot) << "row " << i;
    EXPECT_NEAR(fromModel->distance, fromFoot->distance, 1e-12) << "row " << i;
    // Certified: never farther than the cold global search (closer only where its clustering misses).
    EXPECT_LE(fromModel->distance, cold.distance + 1e-12) << "row " << i;
    EXPECT_NEAR((fromModel->position - fromFoot->position).norm(), 0.0, 1e-9) << "row " << i;
    // The answer's model: its foot, and the surface's position there.
    EXPECT_EQ(out.foot.quad, fromModel->foot.quad) << "row " << i;
    EXPECT_NEAR(out.foot.s, fromModel->foot.s, 1e-15) << "row " << i;
    EXPECT_NEAR(out.foot.t, fromModel->foot.t, 1e-15) << "row " << i;
    if (out.hasModel()) EXPECT_NEAR((out.position - fromModel->position).norm(), 0.0, 1e-12) << "row " << i;
  }
  EXPECT_GT(withModel, 0.95 * n);
  // The batch: the single queries' answers for any thread count, its models written in place, and a
  // row without a foot (quad -1) answered by the cold search.
  std::vector<FootModel> batch = models;
  batch[3] = FootModel{};
  const auto one = Q.closestPointsSeeded(Y, models, 1);
  const auto two = Q.closestPointsSeeded(Y, batch, 2, &batch);
  for (int i = 0; i < n; ++i) {
    const auto single = Q.closestPointSeeded(Y.row(i).transpose(), models[i], std::numeric_limits<double>::infinity());
    EXPECT_EQ(one[i].distance, single->distance) << "row " << i;
    if (i != 3) EXPECT_EQ(two[i].distance, single->distance) << "row " << i;
    EXPECT_EQ(batch[i].foot.quad, two[i].foot.quad) << "row " << i;
  }
  EXPECT_EQ(two[3].distance, Q.closestPoint(Y.row(3).transpose()).distance);
  EXPECT_TRUE(batch[3].hasModel());
  // Beyond the cut-off: nullopt, and the output model untouched.
  const Eigen::Vector3d far(1000, 0, 0);
  FootModel untouched;
  untouched.chart = -7;  // a marker no query writes
  EXPECT_FALSE(Q.closestPointSeeded(far, models[0], 1.0, &untouched).has_value());
  EXPECT_EQ(untouched.chart, -7);
  // An inconsistent model is refused, as in the local queries.
  FootModel bad = models[0];
  bad.w = Eigen::Vector2d(0.9, 0.9);
  EXPECT_THROW(Q.closestPointSeeded(Y.row(0).transpose(), bad, 10.0), InvalidInput);
}

TEST(ClosestPoint, SingleColdQueryGivesTheAnswersModel) {
  // closestPoint(x, &model): closestPoint's answer, and the same model the batch writes for that row
  // (one row per batch, so no previous foot bounds the search): it seeds a neighbour's certified
  // query to the cold answer.
  const ManifoldSurface S = makeSurface(genus1Mesh());
  const SurfaceQuery Q(S);
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> u(-2.5, 2.5);
  std::normal_distribution<double> g(0, 1);
  const auto sites = randomPoints(S.nQuads(), 300, 5);
  int withModel = 0;
  for (int i = 0; i < 300; ++i) {
    const Eigen::Vector3d x = S.position(sites[i]) + u(rng) * S.normal(sites[i]);
    FootModel m;
    const ClosestPoint c = Q.closestPoint(x, &m);
    const ClosestPoint plain = Q.closestPoint(x);
    EXPECT_EQ(c.distance, plain.distance) << "point " << i;
    EXPECT_EQ(m.foot.quad, c.foot.quad) << "point " << i;
    EXPECT_EQ(m.foot.s, c.foot.s) << "point " << i;
    EXPECT_EQ(m.foot.t, c.foot.t) << "point " << i;
    std::vector<FootModel> bm;
    Q.closestPoints(x.transpose(), 1, &bm);
    EXPECT_EQ(bm[0].chart, m.chart) << "point " << i;
    if (!m.hasModel()) continue;
    ++withModel;
    EXPECT_EQ((bm[0].position - m.position).norm(), 0.0) << "point " << i;
    EXPECT_NEAR((m.position - c.position).norm(), 0.0, 1e-12) << "point " << i;
    EXPECT_NEAR(std::abs(c.normal.dot(m.du.cross(m.dv).normalized())), 1.0, 1e-9) << "point " << i;
    const Eigen::Vector3d y = x + 0.4 * Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
    const auto seeded = Q.closestPointSeeded(y, m, 10.0);
    ASSERT_TRUE(seeded.has_value()) << "point " << i;
    EXPECT_LE(seeded->distance, Q.closestPoint(y).distance + 1e-12) << "point " << i;
  }
  EXPECT_GT(withModel, 285);
}

TEST(ClosestPoint, QueriesWithoutTheTriangleBvhOrWithoutAnIndex) {
  // rayIndex = false: the same closest points, bit for bit (they never use the triangle BVH); ray casts
  // and tessellation distances are refused. buildIndex = false: only warm-started queries.
  const ManifoldSurface S = makeSurface(genus1Mesh());
  const SurfaceQuery full(S);
  SurfaceQueryOptions o;
  o.rayIndex = false;
  const SurfaceQuery noRays(S, o);
  o.buildIndex = false;
  const SurfaceQuery none(S, o);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-2.5, 2.5);
  const auto sites = randomPoints(S.nQuads(), 200, 9);
  const Eigen::MatrixX3d X = offsetAlongNormals(S, sites, u, rng);
  const auto a = full.closestPoints(X, 2), b = noRays.closestPoints(X, 2);
  for (int i = 0; i < 200; ++i) {
    EXPECT_EQ(a[i].distance, b[i].distance) << "row " << i;
    EXPECT_EQ(a[i].foot.quad, b[i].foot.quad) << "row " << i;
    const Eigen::Vector3d x = X.row(i).transpose();
    EXPECT_EQ(noRays.closestPoint(x).distance, a[i].distance) << "row " << i;
    EXPECT_EQ(noRays.mayBeWithin(x, a[i].distance + 1e-6), true) << "row " << i;
    EXPECT_NEAR(none.closestPointFrom(x, a[i].foot).distance, a[i].distance, 1e-12) << "row " << i;
  }
  const Eigen::Vector3d x = X.row(0).transpose();
  auto expectRefused = [](auto&& call, const std::string& what) {
    try {
      call();
      ADD_FAILURE() << "accepted: " << what;
    } catch (const InvalidInput& e) {
      EXPECT_THAT(e.what(), HasSubstr(what));
    }
  };
  expectRefused([&] { noRays.intersect(x, Eigen::Vector3d(0, 0, 1)); }, "triangle BVH");
  expectRefused([&] { noRays.tessellationDistance(x); }, "triangle BVH");
  expectRefused([&] { none.closestPoint(x); }, "without an index");
  expectRefused([&] { none.closestPoints(X, 1); }, "without an index");
  EXPECT_TRUE(full.intersect(x, -a[0].normal).hit || a[0].signedDistance < 0);
}

TEST(ClosestPoint, InconsistentFootModelsAreRejectedNamingTheRow) {
  const ManifoldSurface S = makeSurface(genus1Mesh());
  const SurfaceQuery Q(S);
  Eigen::MatrixX3d X(2, 3);
  X << 0, 0, 20, 1, 2, 3;
  std::vector<FootModel> models;
  Q.closestPoints(X, 1, &models);
  ASSERT_TRUE(models[1].hasModel());
  auto expectRejected = [&](const FootModel& bad, const std::string& what) {
    std::vector<FootModel> seeds = models;
    seeds[1] = bad;
    try {
      Q.closestPointsFrom(X, seeds, 1);
      ADD_FAILURE() << "accepted: " << what;
    } catch (const InvalidInput& e) {
      EXPECT_THAT(e.what(), HasSubstr("seed 1")) << what;
      EXPECT_THAT(e.what(), HasSubstr(what));
    }
  };
  FootModel m = models[1];
  // A chart that is not a corner of the foot's quad.
  const ChartAtlas& atlas = S.atlas();
  for (int c = 0; c < atlas.nCharts(); ++c) {
    bool corner = false;
    for (int k = 0; k < 4; ++k) corner = corner || atlas.corner(m.foot.quad, k).vertex == c;
    if (!corner) {
      m.chart = c;
      break;
    }
  }
  expectRejected(m, "not a corner of quad");
  m = models[1];
  m.chart = atlas.nCharts() + 3;
  expectRejected(m, "not a corner of quad");
  m = models[1];
  m.duv[2] = std::numeric_limits<double>::quiet_NaN();
  expectRejected(m, "non-finite");
  m = models[1];
  m.w = Eigen::Vector2d(1.2, 0.3);
  expectRejected(m, "outside the chart");
  m = models[1];
  m.foot.quad = S.nQuads();
  expectRejected(m, "is invalid");
  // A plain foot (chart -1) needs no model.
  m = models[1];
  m.chart = -1;
  m.du = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  EXPECT_NO_THROW(Q.closestPointFrom(X.row(1).transpose(), m));
  EXPECT_THROW(Q.closestPointsFrom(X.topRows(1), models, 1), InvalidInput);  // 1 point, 2 seeds
}

// A warm model batch without model output checks each seed as its row runs: over several chunks and
// threads it still names the lowest bad row, and with model output nothing is written before the throw.
TEST(ClosestPoint, BadFootModelInALargeBatchNamesTheLowestRow) {
  const ManifoldSurface S = makeSurface(genus1Mesh());
  const SurfaceQuery Q(S);
  const int n = 3000;  // six chunks of 512 rows
  Eigen::MatrixX3d X(n, 3);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-2, 2);
  for (int i = 0; i < n; ++i) X.row(i) = Eigen::RowVector3d(u(rng), u(rng), u(rng)) * 3.0;
  std::vector<FootModel> models;
  Q.closestPoints(X, 1, &models);
  std::vector<FootModel> seeds = models;
  seeds[2900].w = Eigen::Vector2d(1.5, 0);
  seeds[1100].foot.quad = S.nQuads() + 1;
  seeds[2000].position[1] = std::numeric_limits<double>::infinity();
  for (int threads : {1, 2}) {
    EXPECT_THAT([&] { Q.closestPointsFrom(X, seeds, threads); },
                testing::ThrowsMessage<InvalidInput>(HasSubstr("seed 1100 is invalid")))
        << threads << " threads";
    std::vector<FootModel> out(n);
    EXPECT_THAT([&] { Q.closestPointsFrom(X, seeds, threads, &out); },
                testing::ThrowsMessage<InvalidInput>(HasSubstr("seed 1100 is invalid")));
    for (const FootModel& m : out) ASSERT_FALSE(m.hasModel() || m.foot.valid()) << "written before the throw";
  }
  std::vector<SurfacePoint> feet;
  for (const FootModel& m : models) feet.push_back(m.foot);
  feet[2500].s = std::numeric_limits<double>::quiet_NaN();
  feet[1700].quad = -1;
  for (int threads : {1, 2})
    EXPECT_THAT([&] { Q.closestPointsFrom(X, feet, threads); },
                testing::ThrowsMessage<InvalidInput>(HasSubstr("seed 1700 is invalid (quad -1")))
        << threads << " threads";
  // The good rows alone give the answers of the unchecked path.
  seeds = models;
  const auto a = Q.closestPointsFrom(X, seeds, 2);
  std::vector<FootModel> again;
  const auto b = Q.closestPointsFrom(X, seeds, 1, &again);
  for (int i = 0; i < n; ++i) ASSERT_EQ(a[i].distance, b[i].distance) << i;
}

// The AVX2 build's cluster triangle tests (four triangles in lanes, closest_point.cpp) take, lane by
// lane, the scalar test's operations and Voronoi region: cold, exact and certified queries give the
// same bits with either build. The points: a band of +-3 mm, far points, and the tessellation's own
// vertices and edge midpoints (distance 0 to a triangle, on the regions' borders).
TEST(ClosestPoint, ClusterTestsInLanesGiveTheScalarBits) {
  if (!detail::avx2EvaluationSupported()) GTEST_SKIP() << "this CPU (or build) has no AVX2 evaluation";
  for (const PolygonMesh& m : {genus1Mesh(), genus2Mesh()}) {
    const ManifoldSurface S = makeSurface(m);
    SurfaceQueryOptions eo;
    eo.exact = true;
    const SurfaceQuery Q(S), E(S, eo);
    std::mt19937 rng(31);
    std::uniform_real_distribution<double> u(-3, 3);
    const auto sites = randomPoints(S.nQuads(), 6000, 32);
    const Eigen::MatrixX3d band = offsetAlongNormals(S, sites, u, rng);
    const Eigen::MatrixX3d& V = Q.tessellation().mesh.vertices;
    std::vector<Eigen::Vector3d> pts;
    for (Eigen::Index i = 0; i < band.rows(); ++i) pts.push_back(band.row(i).transpose());
    for (Eigen::Index i = 0; i < 200; ++i) pts.push_back(100.0 * band.row(i).transpose().normalized());
    for (Eigen::Index v = 0; v < V.rows(); v += 3) pts.push_back(V.row(v).transpose());
    for (const auto& f : Q.tessellation().mesh.faces)
      pts.push_back(0.5 * (V.row(f[0]) + V.row(f[1])).transpose());
    Eigen::MatrixX3d X(static_cast<Eigen::Index>(pts.size()), 3);
    for (std::size_t i = 0; i < pts.size(); ++i) X.row(static_cast<Eigen::Index>(i)) = pts[i].transpose();
    std::vector<SurfacePoint> seeds(pts.size());
    for (std::size_t i = 0; i < pts.size(); ++i) seeds[i] = sites[(i * 7) % sites.size()];
    auto run = [&](bool avx2) {
      EXPECT_EQ(detail::useAvx2Evaluation(avx2), avx2);
      std::vector<ClosestPoint> out = Q.closestPoints(X);
      const std::vector<ClosestPoint> ex = E.closestPoints(X), ce = Q.closestPointsSeeded(X, seeds);
      out.insert(out.end(), ex.begin(), ex.end());
      out.insert(out.end(), ce.begin(), ce.end());
      return out;
    };
    const std::vector<ClosestPoint> base = run(false), wide = run(true);
    detail::useAvx2Evaluation(true);
    ASSERT_EQ(base.size(), wide.size());
    long differing = 0, candidates = 0;
    for (std::size_t i = 0; i < base.size(); ++i) {
      const ClosestPoint &a = base[i], &b = wide[i];
      candidates += a.candidates;
      const bool same = a.foot.quad == b.foot.quad && std::memcmp(&a.foot.s, &b.foot.s, sizeof(double)) == 0 &&
                        std::memcmp(&a.foot.t, &b.foot.t, sizeof(double)) == 0 &&
                        std::memcmp(a.position.data(), b.position.data(), 3 * sizeof(double)) == 0 &&
                        std::memcmp(a.normal.data(), b.normal.data(), 3 * sizeof(double)) == 0 &&
                        std::memcmp(&a.signedDistance, &b.signedDistance, sizeof(double)) == 0 &&
                        a.iterations == b.iterations && a.candidates == b.candidates;
      differing += !same;
    }
    EXPECT_GT(candidates, static_cast<long>(base.size()));  // more than one region per query on average
    EXPECT_EQ(differing, 0) << "of " << base.size() << " queries";
  }
}

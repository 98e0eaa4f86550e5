// Joint-space analysis against closed forms: two spheres (fitted smooth surfaces and fine meshes),
// a sphere over a flat plate, interpenetration, pose instancing, convergence with resolution.
#include "carpus/analysis/joint_space.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <iostream>
#include <map>
#include <memory>

#include "carpus/fit/fit.h"
#include "carpus/surface/mesh_query.h"
#include "carpus/surface/tessellation.h"
#include "carpus/surface/error.h"
#include "surface/test_shapes.h"

namespace ca = carpus::analysis;
using ca::Bone;
using ca::PosedBone;
using carpus::kinematics::RigidTransform;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Points on a sphere (Fibonacci spiral), centred at the origin.
Eigen::MatrixX3d spherePoints(double r, int n) {
  Eigen::MatrixX3d P(n, 3);
  const double golden = kPi * (3 - std::sqrt(5.0));
  for (int i = 0; i < n; ++i) {
    const double z = 1 - 2 * (i + 0.5) / n, rho = std::sqrt(1 - z * z), phi = golden * i;
    P.row(i) << r * rho * std::cos(phi), r * rho * std::sin(phi), r * z;
  }
  return P;
}

// A smooth sphere: the cube generator's surface fitted to exact sphere points (fits are cached).
const carpus::ManifoldSurface& fittedSphere(double r) {
  static std::map<double, std::unique_ptr<carpus::ManifoldSurface>> cache;
  auto& slot = cache[r];
  if (!slot) {
    carpus::PolygonMesh cube = carpus::test::cubeMesh();
    cube.vertices.rowwise() -= cube.vertices.colwise().mean();
    carpus::fit::FitOptions o;
    o.scheme = carpus::fit::Scheme::Robust;
    o.maxIterations = 30;
    o.tolerance = 1e-4;
    o.surface.levels = 2;
    const auto res = carpus::fit::fitSurface(spherePoints(r, 3000), carpus::test::poly(cube), o);
    slot = std::make_unique<carpus::ManifoldSurface>(res.surface);
    const auto tess = carpus::tessellate(res.surface, 8);
    const Eigen::VectorXd radial = tess.mesh.vertices.rowwise().norm().array() - r;
    std::cout << "fitted sphere r = " << r << ": fit rms " << res.final.rmsMm << " mm, surface radius error max "
              << radial.cwiseAbs().maxCoeff() << " mm\n";
  }
  return *slot;
}

// Icosphere mesh of radius r (level subdivisions), vertices on the sphere.
carpus::PolygonMesh icosphere(double r, int level) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  std::vector<Eigen::Vector3d> V = {{-1, t, 0}, {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                                    {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  std::vector<std::array<int, 3>> F = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                                       {11, 10, 2}, {10, 7, 6}, {7, 1, 8},   {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                                       {3, 8, 9},  {4, 9, 5},  {2, 4, 11},  {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (auto& v : V) v.normalize();
  for (int l = 0; l < level; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      V.push_back((V[a] + V[b]).normalized());
      return mid[key] = static_cast<int>(V.size()) - 1;
    };
    std::vector<std::array<int, 3>> G;
    for (const auto& f : F) {
      const int a = midpoint(f[0], f[1]), b = midpoint(f[1], f[2]), c = midpoint(f[2], f[0]);
      G.push_back({f[0], a, c});
      G.push_back({f[1], b, a});
      G.push_back({f[2], c, b});
      G.push_back({a, b, c});
    }
    F = G;
  }
  carpus::PolygonMesh m;
  m.vertices.resize(static_cast<Eigen::Index>(V.size()), 3);
  for (std::size_t i = 0; i < V.size(); ++i) m.vertices.row(static_cast<Eigen::Index>(i)) = r * V[i].transpose();
  for (const auto& f : F) m.faces.push_back({f[0], f[1], f[2]});
  return m;
}

// A flat plate: a box [-L, L]^2 x [-h, 0] (top face z = 0), finely triangulated on top.
carpus::PolygonMesh plate(double L, double h, int n) {
  carpus::PolygonMesh m;
  std::vector<Eigen::Vector3d> V;
  auto id = [n](int i, int j) { return i * (n + 1) + j; };
  for (int i = 0; i <= n; ++i)
    for (int j = 0; j <= n; ++j) V.emplace_back(-L + 2 * L * i / n, -L + 2 * L * j / n, 0);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      m.faces.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      m.faces.push_back({id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  // Bottom and sides: a quad box below, sharing the top's rim is not needed for distances from
  // above (signed distance uses the top face's normal), so the bottom is a separate quad.
  const int b = static_cast<int>(V.size());
  V.emplace_back(-L, -L, -h);
  V.emplace_back(L, -L, -h);
  V.emplace_back(L, L, -h);
  V.emplace_back(-L, L, -h);
  m.faces.push_back({b, b + 3, b + 2, b + 1});
  m.vertices.resize(static_cast<Eigen::Index>(V.size()), 3);
  for (std::size_t i = 0; i < V.size(); ++i) m.vertices.row(static_cast<Eigen::Index>(i)) = V[i].transpose();
  return m;
}

RigidTransform translation(const Eigen::Vector3d& t) {
  RigidTransform T;
  T.translation = t;
  return T;
}

RigidTransform rotationAbout(const Eigen::Vector3d& axis, double degrees, const Eigen::Vector3d& t) {
  RigidTransform T;
  T.rotation = Eigen::AngleAxisd(degrees * kPi / 180, axis.normalized()).toRotationMatrix();
  T.translation = t;
  return T;
}

// Area of the cap of sphere A (radius ra, centre 0) within distance d of sphere B (radius rb,
// centre at distance D): points with |p - cB| < rb + d.
double sphereCapArea(double ra, double rb, double D, double d) {
  const double rho = rb + d;
  const double c = std::clamp((ra * ra + D * D - rho * rho) / (2 * ra * D), -1.0, 1.0);
  return 2 * kPi * ra * ra * (1 - c);
}

}  // namespace

TEST(MeshQuery, ExactClosestPointAndSignOnAnIcosphere) {
  const carpus::TriangleMeshQuery q(icosphere(5, 3));
  EXPECT_TRUE(q.isClosed());
  // Outside along a vertex direction: the nearest point is that vertex (vertices lie on the sphere).
  const Eigen::Vector3d v = q.vertices().row(0).transpose();
  const auto out = q.closestPoint(v * 1.4);
  ASSERT_TRUE(out);
  EXPECT_NEAR(out->distance, 0.4 * 5, 1e-12);
  EXPECT_GT(out->signedDistance, 0);
  EXPECT_NEAR((out->position - v).norm(), 0, 1e-12);
  const auto in = q.closestPoint(v * 0.9);
  ASSERT_TRUE(in);
  EXPECT_LT(in->signedDistance, 0);
  EXPECT_LE(in->distance, 0.5 + 1e-12);  // the faces around the vertex are nearer than the vertex
  // Brute force over all triangles agrees.
  double best = 1e9;
  for (Eigen::Index f = 0; f < q.triangles().rows(); ++f)
    best = std::min(best, (carpus::closestPointOnTriangle(v * 0.9, q.vertices().row(q.triangles()(f, 0)),
                                                           q.vertices().row(q.triangles()(f, 1)),
                                                           q.vertices().row(q.triangles()(f, 2))) - v * 0.9).norm());
  EXPECT_NEAR(in->distance, best, 1e-14);
  // Bounded query: nothing within 1 mm of a point 3 mm outside.
  EXPECT_FALSE(q.closestPoint(v * 1.6, 1.0));
  EXPECT_TRUE(q.closestPoint(v * 1.6, 3.5));
  // Ray from the centre hits the sphere (inscribed polyhedron) between 0.95 r and r.
  const auto hit = q.intersect(Eigen::Vector3d::Zero(), Eigen::Vector3d(0.3, -0.2, 0.9));
  ASSERT_TRUE(hit);
  EXPECT_GT(hit->t, 0.95 * 5);
  EXPECT_LE(hit->t, 5 + 1e-12);
  EXPECT_THROW(q.closestPoint(Eigen::Vector3d(NAN, 0, 0)), carpus::InvalidInput);
}

TEST(JointSpace, TwoFittedSpheresMatchTheClosedForm) {
  const double ra = 8, rb = 6, D = 15.2;  // gap 1.2 mm
  const Bone A = Bone::fromSurface("a", fittedSphere(ra));
  const Bone B = Bone::fromSurface("b", fittedSphere(rb));
  const Eigen::Vector3d axis = Eigen::Vector3d(1, 2, -0.5).normalized();
  const PosedBone pa{&A, RigidTransform()}, pb{&B, rotationAbout(Eigen::Vector3d(0.2, 1, 0.3), 35, D * axis)};
  const auto map = ca::distanceMap(pa, {pb});
  EXPECT_EQ(map.penetrating, 0);
  const auto pair = ca::closestPair(pa, pb, map);
  EXPECT_TRUE(pair.refined) << pair.iterations;
  EXPECT_NEAR(pair.distance, D - ra - rb, 3e-3);
  EXPECT_LT((pair.onA - ra * axis).norm(), 0.05);
  EXPECT_LT((pair.onB - (D - rb) * axis).norm(), 0.05);
  // Every sample's distance against the closed form (|x - cB| - rb), within the fit error.
  double worst = 0;
  for (Eigen::Index i = 0; i < map.distance.size(); ++i) {
    if (!std::isfinite(map.distance[i])) continue;
    worst = std::max(worst, std::abs(map.distance[i] - ((map.points.row(i).transpose() - D * axis).norm() - rb)));
  }
  EXPECT_LT(worst, 4e-3);
  const ca::ContactField field(pa, pb, map);
  for (double d : {2.0, 3.0}) {
    const auto c = field.region(d);
    const double exact = sphereCapArea(ra, rb, D, d);
    std::cout << "fitted spheres: threshold " << d << " mm: area " << c.area << " mm^2, closed form " << exact
              << " (" << 100 * (c.area / exact - 1) << "%)\n";
    EXPECT_NEAR(c.area / exact, 1.0, 0.005);
    // The centroid of a spherical cap (on the surface) lies on the axis at (ra + ra cos0) / 2.
    const double cos0 = 1 - exact / (2 * kPi * ra * ra);
    EXPECT_LT((c.centroid - 0.5 * ra * (1 + cos0) * axis).norm(), 0.02);
  }
}

TEST(JointSpace, TwoMeshSpheresMatchTheClosedForm) {
  const double ra = 8, rb = 6, D = 15.2;
  const Bone A = Bone::fromMesh("a", icosphere(ra, 6));
  const Bone B = Bone::fromMesh("b", icosphere(rb, 5));
  const Eigen::Vector3d axis = Eigen::Vector3d(-0.3, 0.1, 1).normalized();
  const PosedBone pa{&A, RigidTransform()}, pb{&B, translation(D * axis)};
  const auto map = ca::distanceMap(pa, {pb});
  const auto pair = ca::closestPair(pa, pb, map);
  EXPECT_NEAR(pair.distance, D - ra - rb, 5e-3);  // chord error of the level-5 icosphere ~ 2e-3 mm
  const double d = 2.5;
  const auto c = ca::contactRegion(map.points, A.triangles(), map.distance, d, map.maxDistance);
  const double exact = sphereCapArea(ra, rb, D, d);
  std::cout << "mesh spheres: threshold " << d << " mm: area " << c.area << " mm^2, closed form " << exact << "\n";
  EXPECT_NEAR(c.area / exact, 1.0, 0.01);
}

TEST(JointSpace, SphereOverAPlateGivesTheCapAreaAndConverges) {
  const double r = 7, gap = 0.8, d = 2.0, exact = 2 * kPi * r * (d - gap);
  const Bone P = Bone::fromMesh("plate", plate(40, 5, 20));
  std::vector<double> errLinear, errField;
  const int resolutions[] = {2, 4, 8, 16};
  for (int res : resolutions) {
    ca::BoneOptions bo;
    bo.resolution = res;
    const Bone S = Bone::fromSurface("sphere", fittedSphere(r), bo);
    const PosedBone ps{&S, translation(Eigen::Vector3d(0.3, -0.2, r + gap))}, pp{&P, RigidTransform()};
    const auto map = ca::distanceMap(ps, {pp});
    const auto pair = ca::closestPair(ps, pp, map);
    EXPECT_NEAR(pair.distance, gap, 3e-3);
    const auto lin = ca::contactRegion(map.points, S.triangles(), map.distance, d, map.maxDistance);
    const ca::ContactField field(ps, pp, map);
    const auto c = field.region(d);
    errLinear.push_back(std::abs(lin.area - exact) / exact);
    errField.push_back(std::abs(c.area - exact) / exact);
    std::cout << "sphere over plate, resolution " << res << ": area linear " << lin.area << ", refined " << c.area
              << " mm^2 (exact " << exact << "), relative errors " << errLinear.back() << ", " << errField.back()
              << " (" << field.midpointQueries() << " midpoint queries)\n";
    // The centroid of the cap lies below the sphere centre.
    EXPECT_LT((c.centroid - Eigen::Vector3d(0.3, -0.2, c.centroid.z())).norm(), 0.01);
    if (res >= 8) {
      EXPECT_NEAR(c.area / exact, 1.0, 0.005);
      // Threshold for a target area: d = gap + A / (2 pi r).
      const auto t = field.thresholdForArea(30.0);
      ASSERT_TRUE(t);
      EXPECT_NEAR(*t, gap + 30.0 / (2 * kPi * r), 3e-3);
      EXPECT_FALSE(field.thresholdForArea(1e4));
      // The solver brackets next to the linear-interpolation root, from above or below: for several
      // targets the refined area at the answer is the target, and the answer the closed form's.
      for (double target : {2.0, 12.0, 45.0, 80.0}) {
        const auto tt = field.thresholdForArea(target);
        ASSERT_TRUE(tt) << "target " << target;
        EXPECT_NEAR(field.areaBelow(*tt), target, 1e-4 * target) << "target " << target;
        EXPECT_NEAR(*tt, gap + target / (2 * kPi * r), 3e-3) << "target " << target;
      }
      // An interval whose lower end already gives more than the target returns that end.
      EXPECT_EQ(field.thresholdForArea(5.0, 1.5, 3.0), std::optional<double>(1.5));
      const auto tl = ca::thresholdForArea(map.points, S.triangles(), map.distance, 30.0, map.maxDistance);
      ASSERT_TRUE(tl);
      EXPECT_NEAR(*tl, gap + 30.0 / (2 * kPi * r), 0.02);
    }
  }
  // Observed orders between the coarse resolutions (the finest are at the fit's error floor).
  const double orderLinear = std::log(errLinear[0] / errLinear[2]) / std::log(4.0);
  const double orderField = std::log(errField[0] / errField[1]) / std::log(2.0);
  std::cout << "contact area convergence order: linear " << orderLinear << " (resolution 2 -> 8), refined "
            << orderField << " (2 -> 4)\n";
  EXPECT_GT(orderLinear, 1.5);
  EXPECT_LT(errField[2], errLinear[2]);
}

TEST(JointSpace, InterpenetrationGivesNegativeDistances) {
  const Bone A = Bone::fromSurface("a", fittedSphere(8));
  const Bone B = Bone::fromSurface("b", fittedSphere(6));
  const double D = 13.0;  // overlap 1 mm
  const PosedBone pa{&A, RigidTransform()}, pb{&B, translation(Eigen::Vector3d(D, 0, 0))};
  const auto map = ca::distanceMap(pa, {pb});
  EXPECT_GT(map.penetrating, 0);
  const auto pair = ca::closestPair(pa, pb, map);
  EXPECT_TRUE(pair.interpenetrating);
  EXPECT_NEAR(pair.distance, D - 8 - 6, 0.05);  // deepest sample
  for (Eigen::Index i = 0; i < map.distance.size(); ++i)
    if (std::isfinite(map.distance[i]))
      ASSERT_NEAR(map.distance[i], (map.points.row(i) - Eigen::RowVector3d(D, 0, 0)).norm() - 6, 4e-3) << i;
}

TEST(JointSpace, PosesGiveTheSameDistancesAsExplicitlyMovedSurfaces) {
  const carpus::ManifoldSurface& sa = fittedSphere(8);
  carpus::PolygonMesh cube = carpus::test::voxelSurface({{0, 0, 0}, {1, 0, 0}}, 6.0);
  const Bone B = Bone::fromSurface("b", carpus::ManifoldSurface::fromGenerator(carpus::test::poly(cube)));
  const RigidTransform TA = rotationAbout(Eigen::Vector3d(1, 1, 0), 25, Eigen::Vector3d(3, -2, 1));
  const RigidTransform TB = rotationAbout(Eigen::Vector3d(0, 1, 1), -40, Eigen::Vector3d(-1, 4, 15));
  // Explicitly moved copies: every control point (and vertex) transformed.
  auto moved = [](const carpus::ManifoldSurface& s, const RigidTransform& T) {
    return carpus::ManifoldSurface(s.sharedTopology(), T.applyToRows(s.generatorPositions()),
                                   T.applyToRows(s.manifoldPositions()), T.applyToRows(s.controlPoints()));
  };
  const Bone A = Bone::fromSurface("a", sa), A2 = Bone::fromSurface("a", moved(sa, TA));
  const Bone B2 = Bone::fromSurface("b", moved(*B.surface(), TB));
  ca::DistanceMapOptions o;
  o.maxDistance = 1e9;
  const auto posed = ca::distanceMap({&A, TA}, {{&B, TB}}, o);
  const auto expl = ca::distanceMap({&A2, RigidTransform()}, {{&B2, RigidTransform()}}, o);
  ASSERT_EQ(posed.distance.size(), expl.distance.size());
  EXPECT_LT((posed.points - expl.points).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((posed.distance - expl.distance).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((posed.closest - expl.closest).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(JointSpace, NearestOfSeveralBonesAndThreadIndependence) {
  const Bone A = Bone::fromSurface("a", fittedSphere(8));
  const Bone B = Bone::fromSurface("b", fittedSphere(6));
  const Bone C = Bone::fromMesh("c", icosphere(5, 4));
  const std::vector<PosedBone> others{{&B, translation(Eigen::Vector3d(15, 0, 0))},
                                      {&C, translation(Eigen::Vector3d(-14, 0, 0))}};
  ca::DistanceMapOptions o;
  o.alongNormal = true;
  o.threads = 1;
  const auto m1 = ca::distanceMap({&A, RigidTransform()}, others, o);
  o.threads = 2;
  const auto m2 = ca::distanceMap({&A, RigidTransform()}, others, o);
  EXPECT_EQ((m1.distance - m2.distance).cwiseAbs().maxCoeff() == 0 ||
                (m1.distance.array().isInf() == m2.distance.array().isInf()).all(),
            true);
  for (Eigen::Index i = 0; i < m1.distance.size(); ++i) {
    ASSERT_TRUE(m1.distance[i] == m2.distance[i]) << i;
    ASSERT_EQ(m1.nearest[i], m2.nearest[i]);
    const double x = m1.points(i, 0);
    if (m1.nearest[i] == 0) EXPECT_GT(x, 0) << i;
    if (m1.nearest[i] == 1) EXPECT_LT(x, 0) << i;
    // Along the normal of the point facing B, the ray distance equals the gap.
  }
  Eigen::Index iB = 0;
  m1.points.col(0).maxCoeff(&iB);
  EXPECT_NEAR(m1.normalDistance[iB], 1.0, 0.01);
  EXPECT_NEAR(m1.distance[iB], 1.0, 0.01);
  EXPECT_THROW(ca::distanceMap({&A, RigidTransform()}, {}, o), carpus::InvalidInput);
}

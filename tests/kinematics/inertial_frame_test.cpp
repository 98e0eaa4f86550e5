#include "carpus/kinematics/inertial_frame.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <filesystem>
#include <functional>
#include <random>

#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"

namespace ck = carpus::kinematics;
using ::testing::AllOf;
using ::testing::HasSubstr;

namespace {

// Box [-a/2, a/2] x [-b/2, b/2] x [-c/2, c/2] as 6 outward quads.
carpus::PolygonMesh boxMesh(double a, double b, double c) {
  carpus::PolygonMesh m;
  m.vertices.resize(8, 3);
  for (int i = 0; i < 8; ++i)
    m.vertices.row(i) << ((i & 1) ? 0.5 : -0.5) * a, ((i & 2) ? 0.5 : -0.5) * b, ((i & 4) ? 0.5 : -0.5) * c;
  m.faces = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};
  return m;
}

carpus::PolygonMesh triangulated(const carpus::PolygonMesh& m) {
  carpus::PolygonMesh t;
  t.vertices = m.vertices;
  for (const auto& f : m.faces)
    for (size_t k = 1; k + 1 < f.size(); ++k) t.faces.push_back({f[0], f[k], f[k + 1]});
  return t;
}

// UV sphere (poles + nLat-1 rings of nLon vertices; quads between rings), mapped by `map`.
carpus::PolygonMesh uvMesh(int nLat, int nLon, const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& map) {
  carpus::PolygonMesh m;
  const int nv = 2 + (nLat - 1) * nLon;
  m.vertices.resize(nv, 3);
  m.vertices.row(0) = map(Eigen::Vector3d(0, 0, 1)).transpose();
  for (int k = 1; k < nLat; ++k) {
    const double th = ck::kPi * k / nLat;
    for (int j = 0; j < nLon; ++j) {
      const double ph = 2.0 * ck::kPi * j / nLon;
      m.vertices.row(1 + (k - 1) * nLon + j) =
          map(Eigen::Vector3d(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th))).transpose();
    }
  }
  m.vertices.row(nv - 1) = map(Eigen::Vector3d(0, 0, -1)).transpose();
  auto ring = [&](int k, int j) { return 1 + (k - 1) * nLon + ((j % nLon) + nLon) % nLon; };
  for (int j = 0; j < nLon; ++j) m.faces.push_back({0, ring(1, j), ring(1, j + 1)});
  for (int k = 1; k + 1 < nLat; ++k)
    for (int j = 0; j < nLon; ++j) m.faces.push_back({ring(k, j), ring(k + 1, j), ring(k + 1, j + 1), ring(k, j + 1)});
  for (int j = 0; j < nLon; ++j) m.faces.push_back({ring(nLat - 1, j), nv - 1, ring(nLat - 1, j + 1)});
  return m;
}

carpus::PolygonMesh ellipsoid(double a, double b, double c, int nLat) {
  return uvMesh(nLat, 2 * nLat, [=](const Eigen::Vector3d& u) { return Eigen::Vector3d(a * u.x(), b * u.y(), c * u.z()); });
}

// An egg: ellipsoid scaled radially by 1 + 0.15 u^3 + 0.15 v^3 (star-shaped, so still a simple closed
// surface), reaching farther toward +x and +y (volume skewness ~0.1 along both axes). (A linear radial
// factor would not do: to first order it only shifts the ellipsoid.)
carpus::PolygonMesh egg(int nLat) {
  return uvMesh(nLat, 2 * nLat, [](const Eigen::Vector3d& u) -> Eigen::Vector3d {
    const double f = 1.0 + 0.15 * u.x() * u.x() * u.x() + 0.15 * u.y() * u.y() * u.y();
    return Eigen::Vector3d(3.0 * u.x(), 2.0 * u.y(), 1.2 * u.z()) * f;
  });
}

carpus::PolygonMesh transformed(const carpus::PolygonMesh& m, const ck::RigidTransform& t) {
  carpus::PolygonMesh out = m;
  out.vertices = t.applyToRows(m.vertices);
  return out;
}

ck::RigidTransform randomRigid(std::mt19937& rng, double angle) {
  std::normal_distribution<double> g(0.0, 1.0);
  return ck::RigidTransform{ck::rotationFromAngleAxis(Eigen::Vector3d(g(rng), g(rng), g(rng)), angle),
                            Eigen::Vector3d(40 * g(rng), 40 * g(rng), 40 * g(rng))};
}

std::string messageOf(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const carpus::InvalidInput& e) {
    return e.what();
  }
  return "(no exception)";
}

void expectRightHandedOrthonormal(const Eigen::Matrix3d& e) {
  EXPECT_LT((e.transpose() * e - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_NEAR(e.determinant(), 1.0, 1e-12);
}

}  // namespace

TEST(InertialProperties, BoxIsExact) {
  const double a = 6.0, b = 4.0, c = 2.0, v = a * b * c;
  std::mt19937 rng(31);
  // Rotated and placed far from the origin, as bones are in CT coordinates.
  const ck::RigidTransform place = randomRigid(rng, 1.1);
  for (const carpus::PolygonMesh& base : {boxMesh(a, b, c), triangulated(boxMesh(a, b, c))}) {
    const ck::InertialProperties p = ck::inertialProperties(transformed(base, place));
    EXPECT_NEAR(p.volume, v, 1e-9 * v);
    EXPECT_NEAR((p.centroid - place.translation).norm(), 0.0, 1e-9 * a);
    const Eigen::Vector3d moments(v / 12 * (b * b + c * c), v / 12 * (a * a + c * c), v / 12 * (a * a + b * b));
    const Eigen::Matrix3d expected = place.rotation * moments.asDiagonal() * place.rotation.transpose();
    EXPECT_LT((p.inertia - expected).cwiseAbs().maxCoeff(), 1e-9 * moments.maxCoeff());
    EXPECT_NEAR((p.principalMoments - moments).cwiseAbs().maxCoeff(), 0.0, 1e-9 * moments.maxCoeff());
    expectRightHandedOrthonormal(p.axes);
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(std::abs(p.axes.col(i).dot(place.rotation.col(i))), 1.0, 1e-9);
    // Symmetric solid: third moments vanish, the fallback sign rule applies (largest component > 0).
    for (int i = 0; i < 2; ++i) {
      EXPECT_NEAR(p.thirdMoments(i), 0.0, 1e-9 * v * a * a * a);
      Eigen::Index k = 0;
      p.axes.col(i).cwiseAbs().maxCoeff(&k);
      EXPECT_GT(p.axes(k, i), 0.0);
    }
    EXPECT_TRUE(p.frame.rotation.isApprox(p.axes, 0.0));
    EXPECT_EQ(p.frame.translation, p.centroid);
    EXPECT_GT(p.relativeMomentGap, 0.1);
  }
}

TEST(InertialProperties, EllipsoidMatchesAnalyticValues) {
  const double a = 3.0, b = 2.0, c = 1.2;
  const double v = 4.0 / 3.0 * ck::kPi * a * b * c;
  const Eigen::Vector3d moments(v / 5 * (b * b + c * c), v / 5 * (a * a + c * c), v / 5 * (a * a + b * b));
  const ck::InertialProperties coarse = ck::inertialProperties(ellipsoid(a, b, c, 64));
  const ck::InertialProperties fine = ck::inertialProperties(ellipsoid(a, b, c, 128));
  // The inscribed polyhedron converges as h^2: the fine mesh is within 1e-3, and Richardson
  // extrapolation of the two (error O(h^4)) within 1e-5.
  EXPECT_NEAR(fine.volume, v, 1e-3 * v);
  EXPECT_LT(fine.volume, v);  // inscribed
  EXPECT_NEAR((4.0 * fine.volume - coarse.volume) / 3.0, v, 1e-5 * v);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(fine.principalMoments(i), moments(i), 1e-3 * moments(i));
    EXPECT_NEAR((4.0 * fine.principalMoments(i) - coarse.principalMoments(i)) / 3.0, moments(i), 1e-5 * moments(i));
  }
  EXPECT_NEAR(fine.centroid.norm(), 0.0, 1e-12);
  // Principal axes = coordinate axes (by symmetry, exactly), smallest moment along the longest axis.
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(std::abs(fine.axes(i, i)), 1.0, 1e-12);
  expectRightHandedOrthonormal(fine.axes);
}

TEST(InertialProperties, AxisSignsFollowTheShapeAndAreStable) {
  const carpus::PolygonMesh base = egg(64);
  const ck::InertialProperties p = ck::inertialProperties(base);
  expectRightHandedOrthonormal(p.axes);
  // The egg reaches farther toward +x and +y: the sign rule makes e1 ~ +x and e2 ~ +y.
  EXPECT_GT(p.axes(0, 0), 0.9);
  EXPECT_GT(p.axes(1, 1), 0.9);
  EXPECT_GT(p.thirdMoments(0), 0.0);
  EXPECT_GT(p.thirdMoments(1), 0.0);

  std::mt19937 rng(32);
  // Equivariance under a large rigid motion: the axes rotate with the shape (no coordinate-dependent rule).
  for (int k = 0; k < 5; ++k) {
    const ck::RigidTransform q = randomRigid(rng, 2.5);
    const ck::InertialProperties pq = ck::inertialProperties(transformed(base, q));
    EXPECT_NEAR(pq.volume, p.volume, 1e-11 * p.volume);
    EXPECT_NEAR((pq.centroid - q.apply(p.centroid)).norm(), 0.0, 1e-10);
    EXPECT_LT((pq.axes - q.rotation * p.axes).cwiseAbs().maxCoeff(), 1e-9);
  }
  // Small perturbations (vertex noise 0.005 mm and a 1-degree rigid motion): no sign flips.
  std::uniform_real_distribution<double> noise(-0.005, 0.005);
  for (int k = 0; k < 20; ++k) {
    carpus::PolygonMesh m = base;
    for (int i = 0; i < m.nVertices(); ++i)
      for (int j = 0; j < 3; ++j) m.vertices(i, j) += noise(rng);
    const ck::RigidTransform q = randomRigid(rng, ck::degToRad(1.0));
    const ck::InertialProperties pq = ck::inertialProperties(transformed(m, q));
    for (int i = 0; i < 3; ++i) EXPECT_GT(pq.axes.col(i).dot(q.rotation * p.axes.col(i)), 0.999) << k << " " << i;
  }
  // Same for a symmetric box (fallback rule), with noise far below the skewness threshold.
  const ck::RigidTransform place{ck::rotationFromAngleAxis(Eigen::Vector3d(1, 2, 3), 0.3), Eigen::Vector3d(50, 20, -10)};
  const carpus::PolygonMesh box = transformed(boxMesh(6, 4, 2), place);
  const ck::InertialProperties pb = ck::inertialProperties(box);
  std::uniform_real_distribution<double> tiny(-1e-5, 1e-5);
  for (int k = 0; k < 20; ++k) {
    carpus::PolygonMesh m = box;
    for (int i = 0; i < m.nVertices(); ++i)
      for (int j = 0; j < 3; ++j) m.vertices(i, j) += tiny(rng);
    const ck::InertialProperties pm = ck::inertialProperties(m);
    for (int i = 0; i < 3; ++i) EXPECT_GT(pm.axes.col(i).dot(pb.axes.col(i)), 0.999) << k << " " << i;
  }
}

TEST(InertialProperties, RejectsOpenInvertedAndBrokenMeshes) {
  carpus::PolygonMesh open = boxMesh(1, 2, 3);
  open.faces.pop_back();
  EXPECT_THAT(messageOf([&] { ck::inertialProperties(open, "lun.vtk"); }),
              AllOf(HasSubstr("lun.vtk: "), HasSubstr("not closed"), HasSubstr("4 boundary edges")));

  carpus::PolygonMesh inverted = boxMesh(1, 2, 3);
  for (auto& f : inverted.faces) std::reverse(f.begin(), f.end());
  EXPECT_THAT(messageOf([&] { ck::inertialProperties(inverted, "sca.ply"); }),
              AllOf(HasSubstr("sca.ply: "), HasSubstr("negative volume -"), HasSubstr("inverted orientation")));

  carpus::PolygonMesh flipped = boxMesh(1, 2, 3);
  std::reverse(flipped.faces[2].begin(), flipped.faces[2].end());
  EXPECT_THAT(messageOf([&] { ck::inertialProperties(flipped); }),
              AllOf(HasSubstr("twice in the same direction"), HasSubstr("inconsistent face orientation")));

  carpus::PolygonMesh badIndex = boxMesh(1, 2, 3);
  badIndex.faces[0][1] = 8;
  EXPECT_THAT(messageOf([&] { ck::inertialProperties(badIndex); }), HasSubstr("face 0 has vertex index 8"));

  carpus::PolygonMesh nan = boxMesh(1, 2, 3);
  nan.vertices(3, 1) = std::nan("");
  EXPECT_THAT(messageOf([&] { ck::inertialProperties(nan); }), HasSubstr("vertex 3 has a non-finite coordinate"));

  carpus::PolygonMesh flat = boxMesh(1, 2, 0);  // closed but zero volume
  EXPECT_THAT(messageOf([&] { ck::inertialProperties(flat); }), HasSubstr("zero volume"));

  carpus::PolygonMesh tiny;
  tiny.vertices.resize(3, 3);
  tiny.vertices.setZero();
  tiny.faces = {{0, 1, 2}};
  EXPECT_THAT(messageOf([&] { ck::inertialProperties(tiny); }), HasSubstr("3 vertices"));
}

TEST(InertialProperties, RealLunateIfAvailable) {
  const std::string path = std::string(CARPUS_SHARED_DATA_DIR) + "/manske-carpal/ControlSample1_R_Lunate_Mesh.vtk";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no " << path;
  const carpus::PolygonMesh mesh = carpus::readMesh(path);
  const ck::InertialProperties p = ck::inertialProperties(mesh, path);
  // A lunate is about 1.5-3.5 cm^3 and elongated enough for distinct principal moments.
  EXPECT_GT(p.volume, 1000.0);
  EXPECT_LT(p.volume, 5000.0);
  expectRightHandedOrthonormal(p.axes);
  EXPECT_GT(p.relativeMomentGap, 0.01);
  const Eigen::Vector3d lo = mesh.vertices.colwise().minCoeff().transpose();
  const Eigen::Vector3d hi = mesh.vertices.colwise().maxCoeff().transpose();
  EXPECT_TRUE((p.centroid.array() > lo.array()).all() && (p.centroid.array() < hi.array()).all());
  // Registration-level noise (0.05 mm) does not flip any axis.
  std::mt19937 rng(33);
  std::uniform_real_distribution<double> noise(-0.05, 0.05);
  carpus::PolygonMesh m = mesh;
  for (int i = 0; i < m.nVertices(); ++i)
    for (int j = 0; j < 3; ++j) m.vertices(i, j) += noise(rng);
  const ck::InertialProperties pm = ck::inertialProperties(m);
  for (int i = 0; i < 3; ++i) EXPECT_GT(pm.axes.col(i).dot(p.axes.col(i)), 0.99) << i;
}

TEST(LandmarkFrame, OrthonormalRightHandedAndValidated) {
  const Eigen::Vector3d o(10, 20, 30);
  // x toward the first point, y in the plane of the second.
  const ck::RigidTransform f = ck::frameFromLandmarks(o, o + Eigen::Vector3d(2, 0, 0), o + Eigen::Vector3d(1, 3, 0));
  EXPECT_TRUE(f.rotation.isApprox(Eigen::Matrix3d::Identity(), 1e-15));
  EXPECT_EQ(f.translation, o);
  // ISB-like radius: y (primary) proximal, x (secondary) volar -> z = x cross y.
  const Eigen::Vector3d proximal(0, 0, 5), volarish(1, 0, 0.5);
  const ck::RigidTransform r = ck::frameFromLandmarks(o, o + proximal, o + volarish, 1, 0);
  EXPECT_TRUE(r.rotation.col(1).isApprox(Eigen::Vector3d(0, 0, 1), 1e-15));
  EXPECT_TRUE(r.rotation.col(0).isApprox(Eigen::Vector3d(1, 0, 0), 1e-15));
  EXPECT_TRUE(r.rotation.col(2).isApprox(r.rotation.col(0).cross(r.rotation.col(1)), 1e-15));
  std::mt19937 rng(34);
  std::normal_distribution<double> g(0.0, 1.0);
  for (int k = 0; k < 50; ++k) {
    const Eigen::Vector3d p1(g(rng), g(rng), g(rng)), p2(g(rng), g(rng), g(rng));
    for (int pa = 0; pa < 3; ++pa)
      for (int sa = 0; sa < 3; ++sa) {
        if (pa == sa) continue;
        const ck::RigidTransform t = ck::frameFromLandmarks(o, o + p1, o + p2, pa, sa);
        expectRightHandedOrthonormal(t.rotation);
        EXPECT_TRUE(t.rotation.col(pa).isApprox(p1.normalized(), 1e-12));
        EXPECT_GT(t.rotation.col(sa).dot(p2), 0.0);
      }
  }
  EXPECT_THAT(messageOf([&] { ck::frameFromLandmarks(o, o + Eigen::Vector3d(1, 1, 0), o + Eigen::Vector3d(-2, -2, 0), 0, 1, "radius landmarks"); }),
              AllOf(HasSubstr("radius landmarks: "), HasSubstr("collinear")));
  EXPECT_THAT(messageOf([&] { ck::frameFromLandmarks(o, o, o + Eigen::Vector3d(1, 0, 0)); }),
              HasSubstr("primary point equals the origin"));
  EXPECT_THAT(messageOf([&] { ck::frameFromLandmarks(o, o + Eigen::Vector3d(1, 0, 0), o + Eigen::Vector3d(0, 1, 0), 2, 2); }),
              HasSubstr("two different axes"));
}

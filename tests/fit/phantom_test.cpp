#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>

#include "carpus/fit/phantom.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/point_cloud_io.h"
#include "carpus/surface/polyhedron.h"

using namespace carpus;
using namespace carpus::fit;

namespace {

constexpr double kPi = 3.14159265358979323846;

std::string messageOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InvalidInput& e) {
    return e.what();
  }
  return "<no InvalidInput thrown>";
}

Eigen::Vector3d row(const Eigen::MatrixX3d& M, Eigen::Index i) { return M.row(i).transpose(); }

/// Distance from p to triangle abc (Ericson, Real-Time Collision Detection 5.1.5).
double pointTriangleDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                             const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return (p - a).norm();
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return (p - b).norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return (p - (a + d1 / (d1 - d3) * ab)).norm();
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return (p - c).norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return (p - (a + d2 / (d2 - d6) * ac)).norm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return (p - (b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b))).norm();
  const double denom = 1.0 / (va + vb + vc);
  return (p - (a + ab * (vb * denom) + ac * (vc * denom))).norm();
}

double meshVolume(const PolygonMesh& m, double zRef) {
  double v = 0;
  const Eigen::Vector3d o(0, 0, zRef);
  for (const auto& f : m.faces)
    v += (row(m.vertices, f[0]) - o).dot((row(m.vertices, f[1]) - o).cross(row(m.vertices, f[2]) - o)) / 6.0;
  return v;
}

std::vector<PhantomShape> allShapes(const ShapeVariation& v = {}) {
  std::vector<PhantomShape> s;
  for (const auto& n : phantomShapeNames()) s.push_back(makeShape(n, v));
  return s;
}

}  // namespace

// ------------------------------------------------------------------------------------------------

TEST(PhantomShape, UnknownNameAndBadVariationAreRejected) {
  EXPECT_EQ(phantomShapeNames(),
            (std::vector<std::string>{"scaphoid", "lunate", "capitate", "torus", "radius", "triquetrum", "pisiform",
                                      "trapezium", "trapezoid", "hamate", "ulna", "metacarpal"}));
  EXPECT_EQ(messageOf([] { makeShape("sesamoid"); }),
            "unknown phantom shape 'sesamoid'; known shapes: scaphoid, lunate, capitate, torus, radius, triquetrum, "
            "pisiform, trapezium, trapezoid, hamate, ulna, metacarpal");
  ShapeVariation v;
  v.scale = -1;
  EXPECT_NE(messageOf([&] { makeShape("lunate", v); }).find("variation.scale is -1"), std::string::npos);
  v = {};
  v.proportions.y() = 3;
  EXPECT_NE(messageOf([&] { makeShape("lunate", v); }).find("variation.proportions(1) is 3; expected a value in [0.5, 2]"),
            std::string::npos);
  v = {};
  v.amount = 0.5;
  EXPECT_NE(messageOf([&] { makeShape("torus", v); }).find("variation.amount is 0.5"), std::string::npos);
  const PhantomShape s = makeShape("capitate");
  EXPECT_EQ(messageOf([&] { s.landmark("hook"); }),
            "capitate: unknown landmark 'hook'; landmarks: head_apex, distal_base, neck_radial, neck_ulnar, "
            "body_dorsal, body_palmar");
}

TEST(PhantomShape, GradientMatchesFiniteDifferencesAndIsNearUnitOnTheSurface) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> U(0, 1);
  for (std::uint64_t seed : {0u, 11u}) {
    ShapeVariation var;
    var.seed = seed;
    for (const PhantomShape& s : allShapes(var)) {
      const Eigen::AlignedBox3d& box = s.boundingBox();
      double worst = 0, gmin = 1e9, gmax = 0;
      for (int i = 0; i < 200; ++i) {
        Eigen::Vector3d x;
        for (int k = 0; k < 3; ++k) x(k) = box.min()(k) + U(rng) * box.sizes()(k);
        Eigen::Vector3d g;
        const double f = s.valueAndGradient(x, g);
        EXPECT_EQ(f, s.value(x));
        const double h = 1e-6;
        Eigen::Vector3d fd;
        for (int k = 0; k < 3; ++k) {
          Eigen::Vector3d e = Eigen::Vector3d::Zero();
          e(k) = h;
          fd(k) = (s.value(x + e) - s.value(x - e)) / (2 * h);
        }
        worst = std::max(worst, (fd - g).norm() / std::max(1.0, g.norm()));
        // On the surface: |grad F| ~ 1.
        const Eigen::Vector3d y = s.projectAlongGradient(x);
        const double gn = s.gradient(y).norm();
        gmin = std::min(gmin, gn);
        gmax = std::max(gmax, gn);
      }
      EXPECT_LT(worst, 1e-6) << s.name();
      EXPECT_GT(gmin, 0.5) << s.name();  // lowest in concave blend creases
      EXPECT_LT(gmax, 1.3) << s.name();
    }
  }
}

TEST(PhantomShape, VariationsAreReproducibleAndScaleTheShape) {
  ShapeVariation a;
  a.seed = 3;
  const PhantomShape s1 = makeShape("scaphoid", a), s2 = makeShape("scaphoid", a);
  const Eigen::Vector3d x(1.0, 2.0, 3.0);
  EXPECT_EQ(s1.value(x), s2.value(x));
  a.seed = 4;
  EXPECT_NE(makeShape("scaphoid", a).value(x), s1.value(x));
  // Different instances differ by a few percent to ~15 % in extent.
  const PhantomShape nominal = makeShape("scaphoid");
  const Eigen::Vector3d ratio = s1.boundingBox().sizes().cwiseQuotient(nominal.boundingBox().sizes());
  EXPECT_GT((ratio.array() - 1.0).abs().maxCoeff(), 0.005);
  EXPECT_LT((ratio.array() - 1.0).abs().maxCoeff(), 0.2);
  // Scale and proportions only: F_v(D x) = g F(x), landmarks map by D exactly.
  ShapeVariation b;
  b.scale = 1.2;
  b.proportions = Eigen::Vector3d(1.0, 0.9, 1.1);
  for (const auto& name : phantomShapeNames()) {
    const PhantomShape s0 = makeShape(name), sv = makeShape(name, b);
    const Eigen::Vector3d D = sv.axisScales();
    EXPECT_NEAR((D - Eigen::Vector3d(1.2, 1.08, 1.32)).norm(), 0, 1e-15);
    for (std::size_t i = 0; i < s0.landmarks().size(); ++i) {
      EXPECT_EQ(s0.landmarks()[i].name, sv.landmarks()[i].name);
      EXPECT_LT((sv.landmarks()[i].position - s0.landmarks()[i].position.cwiseProduct(D)).norm(), 1e-9)
          << name << " " << s0.landmarks()[i].name;
    }
  }
}

TEST(PhantomLandmarks, OnTheSurfaceAndConsistentAcrossInstances) {
  for (const auto& name : phantomShapeNames()) {
    const PhantomShape s0 = makeShape(name);
    EXPECT_GE(s0.landmarks().size(), 6u);
    const double size = s0.boundingBox().sizes().norm();
    for (std::uint64_t seed : {1u, 2u, 3u}) {
      ShapeVariation v;
      v.seed = seed;
      v.amount = 0.15;
      const PhantomShape s = makeShape(name, v);
      ASSERT_EQ(s.landmarks().size(), s0.landmarks().size());
      for (std::size_t i = 0; i < s.landmarks().size(); ++i) {
        const auto& l = s.landmarks()[i];
        EXPECT_LT(std::abs(s.value(l.position)), 1e-10) << name << " " << l.name;
        EXPECT_EQ(s.landmark(l.name), l.position);
        // Corresponding anatomy: the landmark moves by a fraction of the bone size only.
        EXPECT_LT((l.position - s0.landmarks()[i].position).norm(), 0.15 * size) << name << " " << l.name;
      }
      // Pairwise landmark distances change by at most ~40 % (same anatomy, another instance).
      for (std::size_t i = 0; i < s.landmarks().size(); ++i)
        for (std::size_t j = i + 1; j < s.landmarks().size(); ++j) {
          const double d0 = (s0.landmarks()[i].position - s0.landmarks()[j].position).norm();
          const double d = (s.landmarks()[i].position - s.landmarks()[j].position).norm();
          EXPECT_NEAR(d / d0, 1.0, 0.4) << name << " " << s.landmarks()[i].name << "-" << s.landmarks()[j].name;
        }
    }
  }
  // A few anatomical relations of the nominal shapes.
  const PhantomShape lun = makeShape("lunate");
  EXPECT_GT(lun.landmark("horn_dorsal").z(), lun.landmark("distal_fossa").z() + 1.0);  // concave distal side
  EXPECT_GT(lun.landmark("horn_palmar").z(), lun.landmark("distal_fossa").z() + 1.0);
  const PhantomShape sca = makeShape("scaphoid");
  const double len = (sca.landmark("tip_distal") - sca.landmark("tip_proximal")).norm();
  const double waist = (sca.landmark("waist_concave") - sca.landmark("waist_convex")).norm();
  EXPECT_GT(len, 20.0);
  EXPECT_LT(len, 30.0);
  EXPECT_LT(waist, 0.45 * len);  // a peanut
}

TEST(PhantomProjection, ConvergesAndMatchesBruteForceOnTheTruthMesh) {
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> U(-1, 1);
  for (const PhantomShape& s : allShapes()) {
    const double h = 0.5;
    const PolygonMesh M = truthMesh(s, h);
    for (int q = 0; q < 40; ++q) {
      const Eigen::Index v = static_cast<Eigen::Index>((q * 7919) % M.nVertices());
      Eigen::Vector3d x = row(M.vertices, v) + 1.0 * U(rng) * row(M.normals, v) +
                          0.3 * Eigen::Vector3d(U(rng), U(rng), U(rng));
      if (s.isOpen() && x.z() < s.cutHeight() + 1.0) x.z() = s.cutHeight() + 1.0;
      const TruthProjection p = s.projectToTruth(x);
      ASSERT_EQ(p.status, Status::Success) << s.name();
      EXPECT_LT(std::abs(s.value(p.point)), 1e-10);
      // Optimality: x - foot is along the normal.
      if (!p.onBoundary) EXPECT_LT((x - p.point).cross(p.normal).norm(), 1e-9) << s.name();
      EXPECT_NEAR(std::abs(p.signedDistance), (x - p.point).norm(), 1e-15);
      EXPECT_EQ(p.signedDistance < 0, s.value(x) < 0);
      double bf = 1e300;
      for (const auto& f : M.faces)
        bf = std::min(bf, pointTriangleDistance(x, row(M.vertices, f[0]), row(M.vertices, f[1]), row(M.vertices, f[2])));
      // Mesh resolution: chords up to h sqrt(3) long, curvature <= 0.55/mm -> sagitta <= 0.05 mm.
      EXPECT_NEAR(bf, std::abs(p.signedDistance), 0.06) << s.name() << " at " << x.transpose();
    }
    // Points anywhere in the box (deep inside, far outside): the global closest point.
    const Eigen::AlignedBox3d& box = s.boundingBox();
    for (int q = 0; q < 25; ++q) {
      Eigen::Vector3d x;
      for (int k = 0; k < 3; ++k) x(k) = box.min()(k) + 0.5 * (U(rng) + 1) * box.sizes()(k);
      const TruthProjection p = s.projectToTruth(x);
      EXPECT_EQ(p.status, Status::Success) << s.name() << " at " << x.transpose();
      EXPECT_LT(std::abs(s.value(p.point)), 1e-10);
      double bf = 1e300;
      for (const auto& f : M.faces)
        bf = std::min(bf, pointTriangleDistance(x, row(M.vertices, f[0]), row(M.vertices, f[1]), row(M.vertices, f[2])));
      EXPECT_NEAR(bf, std::abs(p.signedDistance), 0.06) << s.name() << " at " << x.transpose();
    }
    // Exact signed distance along the normal from a surface point; 0 on the surface.
    for (int q = 0; q < 20; ++q) {
      const Eigen::Vector3d y = row(M.vertices, (q * 104729) % M.nVertices());
      const Eigen::Vector3d n = s.gradient(y).normalized();
      const double d = 0.4 * U(rng);
      EXPECT_NEAR(s.signedDistanceToTruth(y + d * n), d, 1e-9) << s.name();
      EXPECT_LT((s.closestPointOnTruth(y + d * n) - y).norm(), 1e-9);
      EXPECT_EQ(s.signedDistanceToTruth(y), s.value(y) == 0 ? 0.0 : s.signedDistanceToTruth(y));
      EXPECT_LT(std::abs(s.signedDistanceToTruth(y)), 1e-13);
    }
  }
  // Open shape: below the cut the foot is on the boundary curve.
  const PhantomShape r = makeShape("radius");
  const TruthProjection p = r.projectToTruth(Eigen::Vector3d(12, 0, r.cutHeight() - 3));
  EXPECT_TRUE(p.onBoundary);
  EXPECT_EQ(p.point.z(), r.cutHeight());
  EXPECT_LT(std::abs(r.value(p.point)), 1e-10);
}

TEST(PhantomTruthMesh, ManifoldWithTheRightTopologyOnTheSurface) {
  for (const PhantomShape& s : allShapes()) {
    const PolygonMesh M = truthMesh(s, 0.5);
    const Polyhedron P = Polyhedron::fromMesh(M, s.name());
    EXPECT_EQ(P.topology.genus(), s.genus()) << s.name();
    EXPECT_EQ(P.topology.nBoundaryLoops(), s.nBoundaryLoops()) << s.name();
    EXPECT_EQ(P.topology.nComponents(), 1) << s.name();
    double worstF = 0;
    for (int v = 0; v < M.nVertices(); ++v) worstF = std::max(worstF, std::abs(s.value(row(M.vertices, v))));
    EXPECT_LT(worstF, 1e-12) << s.name();
    int inward = 0;
    for (const auto& f : M.faces) {
      const Eigen::Vector3d a = row(M.vertices, f[0]), b = row(M.vertices, f[1]), c = row(M.vertices, f[2]);
      if ((b - a).cross(c - a).dot(s.gradient((a + b + c) / 3)) <= 0) ++inward;
    }
    EXPECT_EQ(inward, 0) << s.name();
    if (s.isOpen()) {
      for (int v = 0; v < P.topology.nVertices(); ++v)
        if (P.topology.isBoundaryVertex(v)) EXPECT_EQ(M.vertices(v, 2), s.cutHeight());
    }
  }
}


// A rigid registration can only recover a rotation that changes the surface: for a small rotation w
// about the centroid c (and a translation u) the normal displacement at x is w.((x - c) x n) + u.n.
// The weakest direction of its area-weighted second moment, translation eliminated, gives the RMS
// normal displacement per radian of the least visible rotation; returned relative to the RMS radius.
namespace {
double leastVisibleRotation(const PolygonMesh& M) {
  double area = 0, radius2 = 0;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& f : M.faces) {
    const Eigen::Vector3d a = row(M.vertices, f[0]), b = row(M.vertices, f[1]), d = row(M.vertices, f[2]);
    const double A = 0.5 * (b - a).cross(d - a).norm();
    area += A;
    c += A * (a + b + d) / 3;
  }
  c /= area;
  Eigen::Matrix<double, 6, 6> info = Eigen::Matrix<double, 6, 6>::Zero();
  for (const auto& f : M.faces) {
    const Eigen::Vector3d a = row(M.vertices, f[0]), b = row(M.vertices, f[1]), d = row(M.vertices, f[2]);
    const Eigen::Vector3d cr = (b - a).cross(d - a), x = (a + b + d) / 3 - c;
    const double A = 0.5 * cr.norm();
    if (A <= 0) continue;
    Eigen::Matrix<double, 6, 1> j;
    j << x.cross(cr / (2 * A)), cr / (2 * A);
    info += A * j * j.transpose();
    radius2 += A * x.squaredNorm();
  }
  info /= area;
  const Eigen::Matrix3d rot = info.topLeftCorner<3, 3>() - info.topRightCorner<3, 3>() *
                                                               info.bottomRightCorner<3, 3>().inverse() *
                                                               info.bottomLeftCorner<3, 3>();
  const double weakest = std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(rot).eigenvalues()(0));
  return std::sqrt(weakest) / std::sqrt(radius2 / area);
}
}  // namespace

// The torus (a body of revolution) has no visible rotation about its axis; every bone shape must
// have one of at least 5% of its RMS radius. The real carpal bones have 16-32% (next test); the
// demo's pose errors reached 1.3 degrees on the former trapezoid at 2.4% (docs/cli.md, "demo").
TEST(PhantomTruthMesh, EveryRotationOfABoneShapeChangesItsSurface) {
  for (const PhantomShape& s : allShapes()) {
    const double r = leastVisibleRotation(truthMesh(s, 0.3));
    if (s.name() == "torus")
      EXPECT_LT(r, 0.02) << s.name();
    else
      EXPECT_GT(r, 0.05) << s.name() << ": RMS normal displacement per radian of its least visible rotation, "
                         << "relative to its RMS radius";
  }
}

TEST(PhantomTruthMesh, RealCarpalBonesAreFarFromBodiesOfRevolution) {
  const std::string dir = std::string(CARPUS_SHARED_DATA_DIR) + "/manske-carpal/";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << "real bone data not found at " << dir << " (../shared/data absent)";
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    if (e.path().extension() != ".vtk") continue;
    const double r = leastVisibleRotation(readMesh(e.path().string()));
    EXPECT_GT(r, 0.15) << e.path().filename();
    EXPECT_LT(r, 0.35) << e.path().filename();
    ++n;
  }
  EXPECT_EQ(n, 10);
}

TEST(PhantomTruthMesh, EnclosedVolumeConvergesWithSpacing) {
  // Torus with an elliptic tube: Pappus, V = 2 pi R * pi b_r b_z.
  const PhantomShape t = makeShape("torus");
  std::map<std::string, double> par(t.parameters().begin(), t.parameters().end());
  const double exact = 2 * kPi * par["ring_radius"] * kPi * par["tube_half_width"] * par["tube_half_height"];
  const double e1 = std::abs(meshVolume(truthMesh(t, 1.0), 0) - exact);
  const double e2 = std::abs(meshVolume(truthMesh(t, 0.5), 0) - exact);
  const double e4 = std::abs(meshVolume(truthMesh(t, 0.25), 0) - exact);
  EXPECT_LT(e2, e1);
  EXPECT_LT(e4, e2);
  EXPECT_LT(e4 / exact, 2e-3);
  // Other shapes: differences shrink (about second order).
  for (const std::string name : {"capitate", "radius"}) {
    const PhantomShape s = makeShape(name);
    const double z = s.isOpen() ? s.cutHeight() : 0.0;
    const double v1 = meshVolume(truthMesh(s, 1.0), z), v2 = meshVolume(truthMesh(s, 0.5), z),
                 v4 = meshVolume(truthMesh(s, 0.25), z);
    EXPECT_GT(v4, 500.0) << name;
    EXPECT_GT(std::abs(v2 - v1), 2.0 * std::abs(v4 - v2)) << name;
    EXPECT_LT(std::abs(v4 - v2) / v4, 3e-3) << name;
  }
}

TEST(PhantomCt, PointsOnSlicesDenseAlongContoursOnTheTruth) {
  for (const std::string name : {"scaphoid", "radius"}) {
    const PhantomShape s = makeShape(name);
    const CtSampling ct = sampleCt(s);
    ASSERT_GT(ct.nSurfacePoints, 3000) << name;
    EXPECT_EQ(ct.nSpuriousPoints, 0);
    EXPECT_EQ(ct.points.rows(), ct.nSurfacePoints);
    EXPECT_EQ((ct.points - ct.cleanPoints).cwiseAbs().maxCoeff(), 0.0);
    EXPECT_GE(*ct.options.sliceOffset, 0.0);
    EXPECT_LT(*ct.options.sliceOffset, 1.0);
    for (std::size_t k = 1; k < ct.slicePositions.size(); ++k)
      EXPECT_NEAR(ct.slicePositions[k] - ct.slicePositions[k - 1], 1.0, 1e-12);
    double worstPlane = 0, worstTruth = 0, dmin = 1e9, dmax = 0;
    for (Eigen::Index i = 0; i < ct.points.rows(); ++i) {
      const Eigen::Vector3d p = row(ct.cleanPoints, i);
      worstPlane = std::max(worstPlane, std::abs(ct.sliceNormal.dot(p) - ct.slicePositions[ct.sliceIndex(i)]));
      if (i % 5 == 0) worstTruth = std::max(worstTruth, std::abs(s.signedDistanceToTruth(p)));
      if (s.isOpen()) EXPECT_GT(p.z(), s.cutHeight());
      if (i + 1 < ct.points.rows() && ct.contourIndex(i + 1) == ct.contourIndex(i)) {
        const double d = (row(ct.cleanPoints, i + 1) - p).norm();
        dmin = std::min(dmin, d);
        dmax = std::max(dmax, d);
      }
    }
    EXPECT_LT(worstPlane, 1e-9) << name;
    EXPECT_LT(worstTruth, 1e-8) << name;
    EXPECT_GT(dmin, 0.095) << name;
    EXPECT_LT(dmax, 0.105) << name;
  }
}

TEST(PhantomCt, TorusSlicesThroughTheHoleGiveTwoContours) {
  const PhantomShape t = makeShape("torus");
  CtOptions o;
  o.sliceSpacing = 0.5;
  o.sliceOffset = 0.25;
  const CtSampling ct = sampleCt(t, o);
  ASSERT_EQ(ct.slicePositions.size(), 10u);  // |z| < b_z = 2.6 on a 0.5 mm lattice offset 0.25
  for (std::size_t k = 0; k < ct.slicePositions.size(); ++k) EXPECT_EQ(ct.contoursPerSlice[k], 2) << k;
  EXPECT_EQ(ct.nContours, 20);
  // Each slice: one outer loop (radius > R) and one inner loop (radius < R).
  std::map<int, std::pair<double, double>> radii;  // contour -> (min, max) of the in-plane radius
  for (Eigen::Index i = 0; i < ct.points.rows(); ++i) {
    const double r = ct.cleanPoints.row(i).head<2>().norm();
    auto& mm = radii.try_emplace(ct.contourIndex(i), 1e9, 0).first->second;
    mm.first = std::min(mm.first, r);
    mm.second = std::max(mm.second, r);
  }
  int outer = 0, inner = 0;
  for (const auto& [c, mm] : radii) {
    if (mm.first > 9.0) ++outer;
    if (mm.second < 9.0) ++inner;
  }
  EXPECT_EQ(outer, 10);
  EXPECT_EQ(inner, 10);
}

TEST(PhantomCt, NoiseHasTheRequestedSigmaInThePlane) {
  const PhantomShape s = makeShape("capitate");
  CtOptions o;
  o.noiseSigma = 0.05;
  o.seed = 21;
  const CtSampling ct = sampleCt(s, o);
  const Eigen::MatrixX3d d = ct.points - ct.cleanPoints;
  EXPECT_LT((d * ct.sliceNormal).cwiseAbs().maxCoeff(), 1e-12);  // in-plane only
  const double n = static_cast<double>(d.rows());
  const Eigen::Vector3d mean = d.colwise().mean();
  const double sx = std::sqrt((d.col(0).array() - mean.x()).square().sum() / (n - 1));
  const double sy = std::sqrt((d.col(1).array() - mean.y()).square().sum() / (n - 1));
  EXPECT_NEAR(sx, 0.05, 0.0025);
  EXPECT_NEAR(sy, 0.05, 0.0025);
  EXPECT_LT(mean.norm(), 0.003);
  // The noise floor is the mean distance to the truth: about sigma sqrt(2/pi) times the in-plane
  // share of the normal.
  EXPECT_GT(ct.noiseFloor, 0.02);
  EXPECT_LT(ct.noiseFloor, 0.05);
  double check = 0;
  for (Eigen::Index i = 0; i < ct.points.rows(); ++i) check += std::abs(s.signedDistanceToTruth(row(ct.points, i)));
  EXPECT_NEAR(ct.noiseFloor, check / n, 1e-12);
  EXPECT_LT(sampleCt(s).noiseFloor, 1e-12);
  // Same options, same data.
  const CtSampling again = sampleCt(s, o);
  EXPECT_EQ((again.points - ct.points).cwiseAbs().maxCoeff(), 0.0);
}

TEST(PhantomCt, MissingCapAndSphereRegionsAreEmpty) {
  const PhantomShape r = makeShape("radius");
  const double top = r.support(Eigen::Vector3d::UnitZ());
  double zmax = -1e9;
  const PolygonMesh M = truthMesh(r, 0.5);
  for (int v = 0; v < M.nVertices(); ++v) zmax = std::max(zmax, M.vertices(v, 2));
  EXPECT_GE(top, zmax);
  EXPECT_LT(top - zmax, 0.03);
  EXPECT_LT(std::abs(r.value(r.closestPointOnTruth(Eigen::Vector3d(0, 0, top + 5)))), 1e-10);
  CtOptions o;
  o.missingHalfSpaces.push_back(missingCap(r, Eigen::Vector3d::UnitZ(), 2.5));
  EXPECT_NEAR(o.missingHalfSpaces[0].offset, top - 2.5, 1e-12);
  const Eigen::Vector3d hole = r.landmark("shaft_radial");
  o.missingSpheres.push_back({hole, 3.0});
  o.spuriousFraction = 0.02;
  const CtSampling ct = sampleCt(r, o);
  int below = 0;
  for (Eigen::Index i = 0; i < ct.points.rows(); ++i) {
    const Eigen::Vector3d p = row(ct.points, i);
    EXPECT_LE(p.z(), top - 2.5);
    EXPECT_GE((p - hole).norm(), 3.0);
    if (p.z() > top - 4.0) ++below;
  }
  EXPECT_GT(below, 100);  // data right under the missing cap
  const CtSampling full = sampleCt(r);
  EXPECT_LT(ct.nSurfacePoints, full.nSurfacePoints);
}

TEST(PhantomCt, SpuriousFractionIsExactAndInside) {
  const PhantomShape s = makeShape("lunate");
  CtOptions o;
  o.spuriousFraction = 0.02;
  const CtSampling ct = sampleCt(s, o);
  EXPECT_EQ(ct.nSpuriousPoints, std::lround(0.02 * ct.nSurfacePoints));
  EXPECT_EQ(ct.points.rows(), ct.nSurfacePoints + ct.nSpuriousPoints);
  for (Eigen::Index i = ct.nSurfacePoints; i < ct.points.rows(); ++i) {
    ASSERT_TRUE(ct.isSpurious(static_cast<int>(i)));
    EXPECT_EQ(ct.contourIndex(i), -1);
    const Eigen::Vector3d p = row(ct.points, i);
    EXPECT_LE(s.signedDistanceToTruth(p), -0.5);
    EXPECT_LT(std::abs(ct.sliceNormal.dot(p) - ct.slicePositions[ct.sliceIndex(i)]), 1e-9);
  }
  o.spuriousOnSlices = false;
  o.spuriousFraction = 0.05;
  const CtSampling vol = sampleCt(s, o);
  EXPECT_EQ(vol.nSpuriousPoints, std::lround(0.05 * vol.nSurfacePoints));
  for (Eigen::Index i = vol.nSurfacePoints; i < vol.points.rows(); ++i) {
    EXPECT_EQ(vol.sliceIndex(i), -1);
    EXPECT_TRUE(s.isInside(row(vol.points, i)));
  }
}

TEST(PhantomCt, ObliqueSlicesAndRigidMotion) {
  const PhantomShape s = makeShape("capitate");
  CtOptions o;
  o.sliceNormal = Eigen::Vector3d(1, 1, 2);
  o.noiseSigma = 0.02;
  o.spuriousFraction = 0.01;
  const CtSampling a = sampleCt(s, o);
  const Eigen::Vector3d n = Eigen::Vector3d(1, 1, 2).normalized();
  EXPECT_LT((a.sliceNormal - n).norm(), 1e-15);
  double worst = 0;
  for (Eigen::Index i = 0; i < a.points.rows(); ++i)
    worst = std::max(worst, std::abs(n.dot(row(a.points, i)) - a.slicePositions[a.sliceIndex(i)]));
  EXPECT_LT(worst, 1e-9);
  o.rotation = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, -2, 0.5).normalized()).toRotationMatrix();
  o.translation = Eigen::Vector3d(10, -20, 30);
  const CtSampling b = sampleCt(s, o);
  ASSERT_EQ(a.points.rows(), b.points.rows());
  for (Eigen::Index i = 0; i < a.points.rows(); ++i) {
    EXPECT_LT((o.rotation * row(a.points, i) + o.translation - row(b.points, i)).norm(), 1e-12);
    EXPECT_NEAR(b.sliceNormal.dot(row(b.points, i)), b.slicePositions[b.sliceIndex(i)], 1e-9);
  }
  for (std::size_t l = 0; l < a.landmarks.size(); ++l)
    EXPECT_LT((o.rotation * a.landmarks[l].position + o.translation - b.landmarks[l].position).norm(), 1e-12);
  o.rotation(0, 0) += 1e-6;
  EXPECT_NE(messageOf([&] { sampleCt(s, o); }).find("CtOptions.rotation is not a rotation"), std::string::npos);
  CtOptions bad;
  bad.sliceSpacing = 0;
  EXPECT_EQ(messageOf([&] { sampleCt(s, bad); }), "CtOptions.sliceSpacing is 0 mm; expected > 0");
}

TEST(PhantomGenerator, ValidPolyhedraWithTheRightTopology) {
  for (std::uint64_t seed : {0u, 5u}) {
    ShapeVariation v;
    v.seed = seed;
    v.amount = 0.15;
    for (const PhantomShape& s : allShapes(v)) {
      const PolygonMesh g = phantomGenerator(s);
      const Polyhedron P = Polyhedron::fromMesh(g, s.name());
      EXPECT_EQ(P.topology.genus(), s.genus()) << s.name();
      EXPECT_EQ(P.topology.nBoundaryLoops(), s.nBoundaryLoops()) << s.name();
      EXPECT_GE(g.nFaces(), 20);
      EXPECT_LE(g.nFaces(), 200);
      for (int i = 0; i < g.nVertices(); ++i) EXPECT_LT(std::abs(s.value(row(g.vertices, i))), 1e-10);
      // Outward faces: the Newell normal agrees with the mean surface normal at the face's vertices.
      for (const auto& f : g.faces) {
        Eigen::Vector3d nrm = Eigen::Vector3d::Zero(), mean = Eigen::Vector3d::Zero();
        for (std::size_t k = 0; k < f.size(); ++k) {
          nrm += row(g.vertices, f[k]).cross(row(g.vertices, f[(k + 1) % f.size()]));
          mean += s.gradient(row(g.vertices, f[k])).normalized();
        }
        EXPECT_GT(nrm.normalized().dot(mean.normalized()), 0.3) << s.name();
      }
    }
  }
}

TEST(PhantomWrite, WritesPointsTruthGeneratorAndSummary) {
  const std::string dir = std::string(CARPUS_BINARY_DIR) + "/phantom_test_out/torus";
  std::filesystem::remove_all(dir);
  const PhantomShape t = makeShape("torus");
  CtOptions o;
  o.noiseSigma = 0.03;
  o.spuriousFraction = 0.02;
  o.translation = Eigen::Vector3d(1, 2, 3);
  const CtSampling ct = sampleCt(t, o);
  PhantomWriteOptions w;
  w.truthSpacing = 0.5;
  writePhantom(dir, t, ct, w);
  const Eigen::MatrixX3d pts = readPointCloud(dir + "/points.xyz");
  ASSERT_EQ(pts.rows(), ct.points.rows());
  EXPECT_LT((pts - ct.points).cwiseAbs().maxCoeff(), 1e-12);
  const Polyhedron truth = readPolyhedron(dir + "/truth.ply");
  EXPECT_EQ(truth.topology.genus(), 1);
  // truth.ply is in the output frame of the points.
  EXPECT_NEAR(truth.positions.col(2).mean(), 3.0, 0.05);
  const Polyhedron gen = readPolyhedron(dir + "/generator.obj");
  EXPECT_EQ(gen.topology.genus(), 1);
  std::ifstream in(dir + "/summary.json");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string js = ss.str();
  EXPECT_NE(js.find("\"shape\": \"torus\""), std::string::npos);
  EXPECT_NE(js.find("\"spurious_points\": " + std::to_string(ct.nSpuriousPoints)), std::string::npos);
  EXPECT_NE(js.find("\"noise_floor\": "), std::string::npos);
  std::ifstream lm(dir + "/landmarks.csv");
  std::string header;
  std::getline(lm, header);
  EXPECT_EQ(header, "name,x,y,z");
}



TEST(PhantomShape, RandomInstancesKeepTheirTopology) {
  // The largest variation (amount 0.3) with stretched proportions: the truth mesh and the generator
  // keep the topology, the generator faces stay outward.
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    ShapeVariation v;
    v.seed = seed;
    v.amount = 0.3;
    v.proportions = seed == 1 ? Eigen::Vector3d(0.8, 1.2, 1.0) : Eigen::Vector3d(1.2, 1.0, 0.8);
    for (const PhantomShape& s : allShapes(v)) {
      const Polyhedron P = Polyhedron::fromMesh(truthMesh(s, 1.0), s.name());
      EXPECT_EQ(P.topology.genus(), s.genus()) << s.name() << " seed " << seed;
      EXPECT_EQ(P.topology.nBoundaryLoops(), s.nBoundaryLoops()) << s.name() << " seed " << seed;
      EXPECT_EQ(P.topology.nComponents(), 1) << s.name() << " seed " << seed;
      const PolygonMesh g = phantomGenerator(s);
      const Polyhedron G = Polyhedron::fromMesh(g, s.name());
      EXPECT_EQ(G.topology.genus(), s.genus()) << s.name() << " seed " << seed;
      for (const auto& f : g.faces) {
        Eigen::Vector3d nrm = Eigen::Vector3d::Zero(), mean = Eigen::Vector3d::Zero();
        for (std::size_t k = 0; k < f.size(); ++k) {
          nrm += row(g.vertices, f[k]).cross(row(g.vertices, f[(k + 1) % f.size()]));
          mean += s.gradient(row(g.vertices, f[k])).normalized();
        }
        EXPECT_GT(nrm.normalized().dot(mean.normalized()), 0.1) << s.name() << " seed " << seed;
      }
    }
  }
}

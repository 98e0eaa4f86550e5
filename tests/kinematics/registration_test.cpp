// Registration of a reference ManifoldSurface to CT-style scans of the same bone moved by known rigid
// motions. The bones are default surfaces of small voxel generators made here (no fit layer): an
// asymmetric L-shaped set (no symmetry, like a real carpal bone) and a 2x1x1 box (symmetric, to check
// the ambiguity report). Scans: slice planes 1 mm apart in the scanner frame, contour points every
// 0.1 mm on the smooth surface, 0.02 mm Gaussian noise, 30% of the surface removed by a plane.
#include "carpus/kinematics/registration.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <iostream>
#include <limits>
#include <random>
#include <vector>

#include "carpus/surface/closest_point.h"
#include "carpus/surface/error.h"
#include "carpus/surface/tessellation.h"
#include "surface/test_shapes.h"

namespace ck = carpus::kinematics;
using carpus::ManifoldSurface;
using carpus::SurfaceQuery;
using ::testing::HasSubstr;

namespace {

// Default surface of a voxel generator, centred at the generator's vertex mean.
ManifoldSurface voxelBone(const std::vector<std::array<int, 3>>& cells, double size) {
  carpus::PolygonMesh m = carpus::test::voxelSurface(cells, size);
  const Eigen::RowVector3d c = m.vertices.colwise().mean();
  m.vertices.rowwise() -= c;
  return ManifoldSurface::fromGenerator(carpus::test::poly(m));
}

// Asymmetric "carpal bone": a row of three 7 mm voxels with a bump in +y at one end and one in +z in
// the middle, about 21 x 14 x 14 mm. No rotation of the cube group maps the cell set to itself.
const ManifoldSurface& lBone() {
  static const ManifoldSurface S = voxelBone({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {0, 1, 0}, {1, 0, 1}}, 7.0);
  return S;
}
const SurfaceQuery& lQuery() {
  static const SurfaceQuery Q(lBone());
  return Q;
}
const carpus::Tessellation& lFine() {
  static const carpus::Tessellation T = carpus::tessellate(lBone(), 12);
  return T;
}

// 2 x 1 x 1 box of 10 mm voxels: symmetric under three half-turns.
const ManifoldSurface& boxBone() {
  static const ManifoldSurface S = voxelBone({{0, 0, 0}, {1, 0, 0}}, 10.0);
  return S;
}

Eigen::Vector3d randomUnit(std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  return Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
}

ck::RigidTransform randomMotion(std::mt19937& rng, double maxDegrees, double maxMm) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double angle = ck::degToRad(maxDegrees * (0.25 + 0.75 * u(rng)));
  return ck::RigidTransform{ck::rotationFromAngleAxis(randomUnit(rng), angle), maxMm * u(rng) * randomUnit(rng)};
}

struct ScanOptions {
  double sliceMm = 1.0;       // slice spacing in the scanner frame
  double spacingMm = 0.1;     // point spacing along the contours
  double noiseMm = 0.02;      // Gaussian noise per coordinate
  double removeFraction = 0.3;  // fraction of the points removed on one side of a random plane
  double outlierFraction = 0;   // extra random points in the bounding box (+2 mm), fraction of the kept
};

// CT-style scan of T(S): the scanner's slice planes z = z0 + k * slice, intersected with a fine
// tessellation of S placed by T, contour points projected onto the smooth surface, then noise,
// removal and outliers.
Eigen::MatrixX3d ctScan(const SurfaceQuery& Q, const carpus::Tessellation& fine, const ck::RigidTransform& T,
                        const ScanOptions& so, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Eigen::MatrixX3d& V = fine.mesh.vertices;
  // Scanner height of a reference point x: e_z . (R x + t) = m . x + t_z.
  const Eigen::Vector3d m = T.rotation.transpose() * Eigen::Vector3d::UnitZ();
  const Eigen::VectorXd h = V * m + Eigen::VectorXd::Constant(V.rows(), T.translation.z());
  const double z0 = so.sliceMm * u(rng);
  std::vector<Eigen::Vector3d> samples;
  for (const auto& f : fine.mesh.faces) {
    const double lo = std::min({h[f[0]], h[f[1]], h[f[2]]}), hi = std::max({h[f[0]], h[f[1]], h[f[2]]});
    for (double k = std::ceil((lo - z0) / so.sliceMm); z0 + k * so.sliceMm < hi; k += 1) {
      const double level = z0 + k * so.sliceMm;
      std::vector<Eigen::Vector3d> ends;
      for (int e = 0; e < 3; ++e) {
        const int a = f[e], b = f[(e + 1) % 3];
        if ((h[a] < level) != (h[b] < level)) {
          const double s = (level - h[a]) / (h[b] - h[a]);
          ends.push_back((1 - s) * V.row(a).transpose() + s * V.row(b).transpose());
        }
      }
      if (ends.size() != 2) continue;
      const double len = (ends[1] - ends[0]).norm();
      const int count = static_cast<int>(std::floor(len / so.spacingMm + u(rng)));
      for (int j = 0; j < count; ++j) {
        const double s = u(rng);
        samples.push_back((1 - s) * ends[0] + s * ends[1]);
      }
    }
  }
  Eigen::MatrixX3d X(static_cast<Eigen::Index>(samples.size()), 3);
  for (std::size_t i = 0; i < samples.size(); ++i) X.row(static_cast<Eigen::Index>(i)) = samples[i].transpose();
  const std::vector<carpus::ClosestPoint> cps = Q.closestPoints(X);
  std::normal_distribution<double> noise(0.0, so.noiseMm);
  for (Eigen::Index i = 0; i < X.rows(); ++i) {
    const Eigen::Vector3d p = T.apply(cps[static_cast<std::size_t>(i)].position);
    X.row(i) = (p + Eigen::Vector3d(noise(rng), noise(rng), noise(rng))).transpose();
  }
  // Remove removeFraction of the points beyond a random plane.
  const Eigen::Vector3d dir = randomUnit(rng);
  Eigen::VectorXd proj = X * dir;
  std::vector<double> sorted(proj.data(), proj.data() + proj.size());
  const std::size_t cut = static_cast<std::size_t>((1 - so.removeFraction) * static_cast<double>(sorted.size()));
  double threshold = std::numeric_limits<double>::infinity();  // removeFraction 0: keep every point
  if (cut < sorted.size()) {
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(cut), sorted.end());
    threshold = sorted[cut];
  }
  std::vector<Eigen::Vector3d> kept;
  for (Eigen::Index i = 0; i < X.rows(); ++i)
    if (proj[i] < threshold) kept.push_back(X.row(i).transpose());
  const int nOut = static_cast<int>(so.outlierFraction * static_cast<double>(kept.size()));
  if (nOut > 0) {
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
    for (const auto& p : kept) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    lo.array() -= 2;
    hi.array() += 2;
    for (int i = 0; i < nOut; ++i)
      kept.push_back(lo + (hi - lo).cwiseProduct(Eigen::Vector3d(u(rng), u(rng), u(rng))));
  }
  Eigen::MatrixX3d out(static_cast<Eigen::Index>(kept.size()), 3);
  for (std::size_t i = 0; i < kept.size(); ++i) out.row(static_cast<Eigen::Index>(i)) = kept[i].transpose();
  return out;
}

struct Errors {
  double rotationDeg = 0;
  double translationMm = 0;  // |t - t_true|; the bones are centred at the origin
  double maxPointMm = 0;     // max over the surface of |T x - T_true x|
};

Errors errors(const ck::RigidTransform& T, const ck::RigidTransform& truth, const Eigen::MatrixX3d& V) {
  Errors e;
  e.rotationDeg =
      ck::radToDeg(ck::RigidTransform{T.rotation * truth.rotation.transpose(), Eigen::Vector3d::Zero()}.rotationAngle());
  e.translationMm = (T.translation - truth.translation).norm();
  e.maxPointMm = (T.applyToRows(V) - truth.applyToRows(V)).rowwise().norm().maxCoeff();
  return e;
}

}  // namespace

TEST(Registration, RecoversRandomMotionsFromCtScans) {
  std::mt19937 rng(20240611);
  const ScanOptions so;
  double worstRot = 0, worstTrans = 0, worstPoint = 0, worstAmbiguity = 0;
  const int trials = 12;
  for (int trial = 0; trial < trials; ++trial) {
    const ck::RigidTransform truth = randomMotion(rng, 40.0, 10.0);
    const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, so, rng);
    const ck::RegistrationResult r = ck::registerSurface(lQuery(), P);
    const Errors e = errors(r.transform, truth, lFine().mesh.vertices);
    std::cout << "trial " << trial << ": " << P.rows() << " points, truth " << ck::radToDeg(truth.rotationAngle())
              << " deg / " << truth.translation.norm() << " mm; error " << e.rotationDeg << " deg, "
              << e.translationMm << " mm (max over the bone " << e.maxPointMm << " mm); rms " << r.rmsMm
              << " mm, inliers " << r.inlierFraction << ", iterations " << r.iterations << " (+"
              << r.coarseIterations << " coarse), global queries " << r.globalQueries << ", ambiguity "
              << r.ambiguity << " (" << r.distinctSolutions << " solutions of " << r.startsTried << " starts)\n";
    EXPECT_EQ(r.status, carpus::Status::Success) << r.message;
    EXPECT_LT(e.rotationDeg, 0.1) << "trial " << trial;
    EXPECT_LT(e.translationMm, 0.05) << "trial " << trial;
    EXPECT_LT(r.rmsMm, 0.03) << "trial " << trial;
    EXPECT_EQ(r.startsTried, 8);
    worstRot = std::max(worstRot, e.rotationDeg);
    worstTrans = std::max(worstTrans, e.translationMm);
    worstPoint = std::max(worstPoint, e.maxPointMm);
    worstAmbiguity = std::max(worstAmbiguity, r.ambiguity);
  }
  std::cout << "worst of " << trials << ": rotation " << worstRot << " deg, translation " << worstTrans
            << " mm, max point error " << worstPoint << " mm, ambiguity " << worstAmbiguity << "\n";
  RecordProperty("worst_rotation_deg", std::to_string(worstRot));
  RecordProperty("worst_translation_mm", std::to_string(worstTrans));
  // The L shape has no symmetry: no other start reaches a fit nearly as good.
  EXPECT_LT(worstAmbiguity, 0.5);
}

// More random motions, pass/fail only: the principal-axes multi-start must find the right basin for
// every one (with rollStarts = 2, i.e. only the 4 sign choices, 4 of these 40 scans end in the wrong
// basin, see docs/kinematics.md).
TEST(Registration, MultiStartFindsTheRightPoseForManyScans) {
  std::mt19937 rng(5);
  const ScanOptions so;
  const int trials = 40;
  int failures = 0;
  double worstRot = 0, worstTrans = 0;
  for (int trial = 0; trial < trials; ++trial) {
    const ck::RigidTransform truth = randomMotion(rng, 40.0, 10.0);
    const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, so, rng);
    const ck::RegistrationResult r = ck::registerSurface(lQuery(), P);
    const Errors e = errors(r.transform, truth, lFine().mesh.vertices);
    if (e.rotationDeg > 0.1 || e.translationMm > 0.05) {
      ++failures;
      ADD_FAILURE() << "trial " << trial << ": error " << e.rotationDeg << " deg, " << e.translationMm
                    << " mm, rms " << r.rmsMm << ", ambiguity " << r.ambiguity;
    }
    worstRot = std::max(worstRot, e.rotationDeg);
    worstTrans = std::max(worstTrans, e.translationMm);
  }
  std::cout << trials << " scans: " << failures << " failures; worst rotation " << worstRot << " deg, translation "
            << worstTrans << " mm\n";
}

// Without noise the registration is exact: smooth closest points and convergence to 1e-7 rad / 1e-6 mm.
TEST(Registration, NoiseFreeScanIsRecoveredExactly) {
  std::mt19937 rng(11);
  ScanOptions so;
  so.noiseMm = 0;
  const ck::RigidTransform truth = randomMotion(rng, 40.0, 10.0);
  const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, so, rng);
  const ck::RegistrationResult r = ck::registerSurface(lQuery(), P);
  const Errors e = errors(r.transform, truth, lFine().mesh.vertices);
  std::cout << "noise-free: error " << e.rotationDeg << " deg, " << e.translationMm << " mm, max over the bone "
            << e.maxPointMm << " mm, rms " << r.rmsMm << " mm\n";
  EXPECT_EQ(r.status, carpus::Status::Success) << r.message;
  EXPECT_LT(e.maxPointMm, 1e-6);
  EXPECT_LT(r.rmsMm, 1e-6);
  EXPECT_LT(r.maxMm, 1e-6);
}

TEST(Registration, OutliersAreRejectedByTheRobustWeights) {
  std::mt19937 rng(77);
  ScanOptions so;
  so.outlierFraction = 0.05;
  double worstRot = 0, worstTrans = 0;
  for (int trial = 0; trial < 4; ++trial) {
    const ck::RigidTransform truth = randomMotion(rng, 40.0, 10.0);
    const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, so, rng);
    const int nOutliers = static_cast<int>(P.rows()) - static_cast<int>(std::lround(P.rows() / 1.05));
    const ck::RegistrationResult r = ck::registerSurface(lQuery(), P);
    const Errors e = errors(r.transform, truth, lFine().mesh.vertices);
    EXPECT_EQ(r.status, carpus::Status::Success) << r.message;
    EXPECT_LT(e.rotationDeg, 0.1);
    EXPECT_LT(e.translationMm, 0.05);
    EXPECT_LT(r.rmsMm, 0.03);
    // The outliers are the last rows; those far from the surface are not inliers.
    int farOutliers = 0, farInliers = 0;
    for (Eigen::Index i = P.rows() - nOutliers; i < P.rows(); ++i)
      if (std::abs(r.residuals[i]) > 0.2) {
        ++farOutliers;
        farInliers += r.inliers[static_cast<std::size_t>(i)];
      }
    EXPECT_GT(farOutliers, nOutliers / 2);
    EXPECT_EQ(farInliers, 0);
    EXPECT_LT(r.inlierFraction, 0.91);  // trimmed to the best 90% (ceil), the outliers among the rest
    worstRot = std::max(worstRot, e.rotationDeg);
    worstTrans = std::max(worstTrans, e.translationMm);
  }
  std::cout << "5% outliers: worst rotation " << worstRot << " deg, translation " << worstTrans << " mm\n";
}

TEST(Registration, GivenInitialPose) {
  std::mt19937 rng(3);
  const ck::RigidTransform truth = randomMotion(rng, 40.0, 10.0);
  const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, ScanOptions{}, rng);
  ck::RegistrationOptions o;
  // 8 degrees and 3 mm off.
  o.initialTransform =
      ck::RigidTransform{ck::rotationFromAngleAxis(Eigen::Vector3d(1, -2, 0.5), ck::degToRad(8.0)),
                         Eigen::Vector3d(3, 0, 0)} * truth;
  const ck::RegistrationResult r = ck::registerSurface(lQuery(), P, o);
  const Errors e = errors(r.transform, truth, lFine().mesh.vertices);
  EXPECT_EQ(r.status, carpus::Status::Success) << r.message;
  EXPECT_EQ(r.startsTried, 1);
  EXPECT_EQ(r.ambiguity, 0);
  EXPECT_LT(e.rotationDeg, 0.1);
  EXPECT_LT(e.translationMm, 0.05);
  // The same optimum as from the principal-axes start, to the convergence tolerance (same inliers
  // aside: the frozen inlier sets may differ by points at the trimming threshold).
  const ck::RegistrationResult r2 = ck::registerSurface(lQuery(), P);
  EXPECT_LT(errors(r2.transform, r.transform, lFine().mesh.vertices).maxPointMm, 0.01);

  // A non-rigid initial transform is an input error.
  o.initialTransform->rotation(0, 0) += 0.01;
  EXPECT_THROW(ck::registerSurface(lQuery(), P, o), carpus::InvalidInput);
}

// The result is the least-squares optimum of the true distances of the inliers: the gradient of
// sum d_i^2 with respect to a rigid motion of the points vanishes.
TEST(Registration, ResultIsTheLeastSquaresOptimumOfTheInlierDistances) {
  std::mt19937 rng(21);
  const ck::RigidTransform truth = randomMotion(rng, 30.0, 5.0);
  const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, ScanOptions{}, rng);
  const ck::RegistrationResult r = ck::registerSurface(lQuery(), P);
  ASSERT_EQ(r.status, carpus::Status::Success) << r.message;
  const Eigen::MatrixX3d Q = r.transform.inverse().applyToRows(P);  // onto the reference
  const std::vector<carpus::ClosestPoint> cps = lQuery().closestPoints(Q);
  const Eigen::Vector3d c = Q.colwise().mean().transpose();
  Eigen::Matrix<double, 6, 1> grad = Eigen::Matrix<double, 6, 1>::Zero();
  double sum2 = 0;
  int count = 0;
  for (Eigen::Index i = 0; i < Q.rows(); ++i) {
    const carpus::ClosestPoint& cp = cps[static_cast<std::size_t>(i)];
    EXPECT_NEAR(cp.signedDistance, r.residuals[i], 1e-5);
    if (!r.inliers[static_cast<std::size_t>(i)]) continue;
    const Eigen::Vector3d x = Q.row(i).transpose() - c;
    grad.head<3>() += cp.signedDistance * x.cross(cp.normal);
    grad.tail<3>() += cp.signedDistance * cp.normal;
    sum2 += cp.signedDistance * cp.signedDistance;
    ++count;
  }
  const double rms = std::sqrt(sum2 / count);
  EXPECT_NEAR(rms, r.rmsMm, 1e-6);
  // Relative to the size of a single term (rms * count * lever), the gradient is at rounding level of
  // the convergence tolerance.
  const double lever = 10.0;
  std::cout << "gradient at the optimum: rotation " << grad.head<3>().norm() << " mm^2, translation "
            << grad.tail<3>().norm() << " mm (rms " << rms << " mm, " << count << " inliers)\n";
  EXPECT_LT(grad.head<3>().norm(), 1e-4 * rms * count * lever);
  EXPECT_LT(grad.tail<3>().norm(), 1e-4 * rms * count);
}

TEST(Registration, ResultsDoNotDependOnTheThreadCount) {
  std::mt19937 rng(8);
  ScanOptions so;
  so.outlierFraction = 0.05;
  const ck::RigidTransform truth = randomMotion(rng, 40.0, 10.0);
  const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, so, rng);
  ck::RegistrationOptions o1, o2;
  o1.threads = 1;
  o2.threads = 2;
  const ck::RegistrationResult a = ck::registerSurface(lQuery(), P, o1);
  const ck::RegistrationResult b = ck::registerSurface(lQuery(), P, o2);
  EXPECT_TRUE(a.transform.rotation == b.transform.rotation);
  EXPECT_TRUE(a.transform.translation == b.transform.translation);
  EXPECT_EQ(a.rmsMm, b.rmsMm);
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_EQ(a.inliers, b.inliers);
}

// One RegistrationReference for a series of scans gives the same results as the one-call form, and
// the exact global check of every point (GlobalCheck::All) agrees with the default check.
TEST(Registration, ReusedReferenceAndGlobalCheckAll) {
  const ck::RegistrationReference reference(lQuery());
  EXPECT_GT(reference.robustRadiusMm(), 5.0);
  EXPECT_LT(reference.robustRadiusMm(), 15.0);
  std::mt19937 rng(12);
  for (int position = 0; position < 3; ++position) {
    const ck::RigidTransform truth = randomMotion(rng, 40.0, 10.0);
    const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, ScanOptions{}, rng);
    const ck::RegistrationResult a = ck::registerSurface(reference, P);
    const ck::RegistrationResult b = ck::registerSurface(lQuery(), P);
    EXPECT_TRUE(a.transform.rotation == b.transform.rotation);
    EXPECT_TRUE(a.transform.translation == b.transform.translation);
    ck::RegistrationOptions all;
    all.globalCheck = ck::GlobalCheck::All;
    const ck::RegistrationResult c = ck::registerSurface(reference, P, all);
    EXPECT_EQ(c.status, carpus::Status::Success) << c.message;
    EXPECT_GE(c.globalQueries, 2 * P.rows());  // first and last smooth iterations
    EXPECT_LT(errors(c.transform, a.transform, lFine().mesh.vertices).maxPointMm, 1e-5);
  }
}

// A symmetric bone (2 x 1 x 1 box: 8 proper symmetries) fits equally well in several poses: the
// result is one of them, and the ambiguity report says so.
TEST(Registration, SymmetricBoneIsReportedAmbiguous) {
  const SurfaceQuery Q(boxBone());
  const carpus::Tessellation fine = carpus::tessellate(boxBone(), 12);
  std::mt19937 rng(4);
  const ck::RigidTransform truth = randomMotion(rng, 40.0, 10.0);
  const Eigen::MatrixX3d P = ctScan(Q, fine, truth, ScanOptions{}, rng);
  const ck::RegistrationResult r = ck::registerSurface(Q, P);
  std::cout << "symmetric box: ambiguity " << r.ambiguity << ", gap " << r.ambiguityGapMm << " mm, "
            << r.distinctSolutions << " distinct solutions of " << r.startsTried << " starts, " << r.refinedStarts
            << " refined; rms " << r.rmsMm << " mm; rotation error "
            << errors(r.transform, truth, fine.mesh.vertices).rotationDeg << " deg\n";
  EXPECT_EQ(r.status, carpus::Status::Success) << r.message;
  EXPECT_LT(r.rmsMm, 0.03);  // a correct fit in one of the symmetric poses
  EXPECT_GE(r.distinctSolutions, 2);
  EXPECT_GT(r.ambiguity, 0.8);
  EXPECT_LT(r.ambiguityGapMm, 0.01);
}

// Open surface (a tube closed at one end): points beyond the open rim have their foot on the
// boundary, where the distance's gradient is the direction from the foot (not the normal).
TEST(Registration, OpenSurfaceWithBoundary) {
  carpus::PolygonMesh m = carpus::test::tubeMesh(6, 3, 8.0, 24.0);
  m.vertices.col(0) *= 1.3;  // elliptic cross-section: no rotational symmetry about the axis
  m.vertices(0, 1) += 2.0;   // and a bump, so that no half-turn maps it to itself
  const ManifoldSurface S = ManifoldSurface::fromGenerator(carpus::test::poly(m));
  const SurfaceQuery Q(S);
  const carpus::Tessellation fine = carpus::tessellate(S, 12);
  std::mt19937 rng(6);
  ScanOptions so;
  so.removeFraction = 0.1;
  const ck::RigidTransform truth = randomMotion(rng, 20.0, 5.0);
  Eigen::MatrixX3d P = ctScan(Q, fine, truth, so, rng);
  const ck::RegistrationResult r = ck::registerSurface(Q, P);
  const Errors e = errors(r.transform, truth, fine.mesh.vertices);
  std::cout << "open tube: error " << e.rotationDeg << " deg, " << e.translationMm << " mm, rms " << r.rmsMm
            << " mm, ambiguity " << r.ambiguity << "\n";
  EXPECT_EQ(r.status, carpus::Status::Success) << r.message;
  EXPECT_LT(e.rotationDeg, 0.1);
  EXPECT_LT(e.translationMm, 0.05);
}

TEST(Registration, BadInput) {
  std::mt19937 rng(9);
  const ck::RigidTransform truth = randomMotion(rng, 20.0, 5.0);
  Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, ScanOptions{}, rng);

  // A NaN row is named.
  Eigen::MatrixX3d bad = P;
  bad(17, 1) = std::numeric_limits<double>::quiet_NaN();
  try {
    ck::registerSurface(lQuery(), bad);
    FAIL() << "no exception";
  } catch (const carpus::InvalidInput& e) {
    EXPECT_THAT(e.what(), HasSubstr("row 17"));
    EXPECT_THAT(e.what(), HasSubstr("nan"));
  }
  bad(17, 1) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(ck::registerSurface(lQuery(), bad), carpus::InvalidInput);
  // Finite, but beyond the closest points' range: named here, not as a query point in the bone's frame.
  bad(17, 1) = 3e152;
  EXPECT_THAT([&] { ck::registerSurface(lQuery(), bad); },
              testing::ThrowsMessage<carpus::InvalidInput>(HasSubstr("point row 17 (0-based) is")));
  EXPECT_THAT([&] { ck::registerSurface(lQuery(), bad); },
              testing::ThrowsMessage<carpus::InvalidInput>(HasSubstr("a coordinate beyond 1e150 mm")));

  // Empty and too few points.
  try {
    ck::registerSurface(lQuery(), Eigen::MatrixX3d(0, 3));
    FAIL() << "no exception";
  } catch (const carpus::InvalidInput& e) {
    EXPECT_THAT(e.what(), HasSubstr("at least 6 points"));
    EXPECT_THAT(e.what(), HasSubstr("got 0"));
  }
  EXPECT_THROW(ck::registerSurface(lQuery(), P.topRows(5)), carpus::InvalidInput);
  // 6 points are accepted (the result may be poor, but it is a result).
  const ck::RegistrationResult six = ck::registerSurface(lQuery(), P.topRows(6));
  EXPECT_TRUE(six.transform.rotation.allFinite());
  EXPECT_TRUE(six.transform.translation.allFinite());

  // Points in micrometres (x 1000): far larger than the surface.
  try {
    ck::registerSurface(lQuery(), P * 1000.0);
    FAIL() << "no exception";
  } catch (const carpus::InvalidInput& e) {
    EXPECT_THAT(e.what(), HasSubstr("far larger than the reference surface"));
  }
  // Far away but the right size is fine (the principal-axes start aligns centroids).
  const Eigen::MatrixX3d far = P.rowwise() + Eigen::RowVector3d(1e4, -2e4, 5e3);
  const ck::RegistrationResult rf = ck::registerSurface(lQuery(), far);
  EXPECT_EQ(rf.status, carpus::Status::Success) << rf.message;
  EXPECT_LT((rf.transform.translation - truth.translation - Eigen::Vector3d(1e4, -2e4, 5e3)).norm(), 0.05);

  // Bad options.
  auto expectOptionError = [&](auto set, const char* what) {
    ck::RegistrationOptions o;
    set(o);
    try {
      ck::registerSurface(lQuery(), P, o);
      ADD_FAILURE() << "no exception for " << what;
    } catch (const carpus::InvalidInput& e) {
      EXPECT_THAT(e.what(), HasSubstr(what));
    }
  };
  expectOptionError([](ck::RegistrationOptions& o) { o.trimFraction = 0; }, "trimFraction");
  expectOptionError([](ck::RegistrationOptions& o) { o.trimFraction = 1.5; }, "trimFraction");
  expectOptionError([](ck::RegistrationOptions& o) { o.rollStarts = 0; }, "rollStarts");
  expectOptionError([](ck::RegistrationOptions& o) { o.maxIterations = 0; }, "maxIterations");
  expectOptionError([](ck::RegistrationOptions& o) { o.minSigmaMm = 0; }, "minSigmaMm");
  expectOptionError([](ck::RegistrationOptions& o) { o.refineRatio = 0.5; }, "refineRatio");
  expectOptionError([](ck::RegistrationOptions& o) { o.rotationTolerance = -1; }, "rotationTolerance");
}

TEST(Registration, IterationLimitIsReported) {
  std::mt19937 rng(10);
  const ck::RigidTransform truth = randomMotion(rng, 30.0, 5.0);
  const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, ScanOptions{}, rng);
  ck::RegistrationOptions o;
  o.maxIterations = 1;
  const ck::RegistrationResult r = ck::registerSurface(lQuery(), P, o);
  EXPECT_EQ(r.status, carpus::Status::NoConvergence);
  EXPECT_THAT(r.message, HasSubstr("no convergence"));
  EXPECT_EQ(r.iterations, 1);
  // The last iterate is still returned and already close.
  EXPECT_LT(errors(r.transform, truth, lFine().mesh.vertices).rotationDeg, 0.5);
}

// The reported precision (rotationSigmaDeg, from the inliers' information matrix and their RMS)
// predicts the scatter of the actual errors where the scan has only independent noise (the scans
// here project onto the reference surface itself, so there is no model error), scales with the
// noise, and names the least determined axis: the long axis of the 2 x 1 x 1 box.
TEST(Registration, ReportedPrecisionPredictsTheErrorsAndNamesTheWeakestAxis) {
  std::mt19937 rng(77);
  std::vector<double> ratios;
  double sigmaAt[2] = {0, 0};
  for (int level = 0; level < 2; ++level) {
    ScanOptions so;
    so.noiseMm = level == 0 ? 0.02 : 0.08;
    so.spacingMm = 0.3;
    for (int trial = 0; trial < 10; ++trial) {
      const ck::RigidTransform truth = randomMotion(rng, 40.0, 10.0);
      const Eigen::MatrixX3d P = ctScan(lQuery(), lFine(), truth, so, rng);
      ck::RegistrationOptions o;
      o.initialTransform = truth;
      const ck::RegistrationResult r = ck::registerSurface(lQuery(), P, o);
      ASSERT_EQ(r.status, carpus::Status::Success) << r.message;
      ASSERT_GT(r.rotationSigmaDeg, 0);
      ASSERT_TRUE(std::isfinite(r.rotationSigmaDeg));
      EXPECT_GT(r.translationSigmaMm, 0);
      EXPECT_NEAR(r.weakestRotationAxis.norm(), 1.0, 1e-9);
      sigmaAt[level] += r.rotationSigmaDeg / 10;
      if (level == 0) ratios.push_back(errors(r.transform, truth, lFine().mesh.vertices).rotationDeg / r.rotationSigmaDeg);
    }
  }
  std::sort(ratios.begin(), ratios.end());
  std::cout << "error / predicted sigma: median " << ratios[5] << ", max " << ratios.back() << "; sigma "
            << sigmaAt[0] << " deg at 0.02 mm noise, " << sigmaAt[1] << " deg at 0.08 mm\n";
  // The error angle combines three axes, each with a sigma <= the largest: median ~1-1.5 sigma.
  EXPECT_GT(ratios[5], 0.2);
  EXPECT_LT(ratios[5], 3.0);
  EXPECT_LT(ratios.back(), 6.0);
  EXPECT_GT(sigmaAt[1] / sigmaAt[0], 3.0);  // 4x the noise
  EXPECT_LT(sigmaAt[1] / sigmaAt[0], 5.0);

  const SurfaceQuery box(boxBone());
  const carpus::Tessellation boxFine = carpus::tessellate(boxBone(), 12);
  const ck::RigidTransform truth = randomMotion(rng, 30.0, 5.0);
  ScanOptions so;
  so.removeFraction = 0;
  const Eigen::MatrixX3d P = ctScan(box, boxFine, truth, so, rng);
  ck::RegistrationOptions o;
  o.initialTransform = truth;
  const ck::RegistrationResult r = ck::registerSurface(box, P, o);
  ASSERT_EQ(r.status, carpus::Status::Success) << r.message;
  EXPECT_GT(std::abs(r.weakestRotationAxis.dot(truth.rotation * Eigen::Vector3d::UnitX())), 0.95)
      << r.weakestRotationAxis.transpose();
}

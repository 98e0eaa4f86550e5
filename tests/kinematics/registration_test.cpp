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
  std::nth_element(sorted.begin(), sorted.begin() + cut, sorted.end());
  const double threshold = sorted[cut];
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
    EXPECT_EQ(r.startsTried, 4);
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

// Rigid registration of a reference bone surface to the bone's points in another scan (design.md 4,
// docs/kinematics.md "Registration").
//
// registerSurface(reference, points) finds the rigid transform T with points ~ T(reference surface):
// x_points = T x_reference, the pose convention of rigid_transform.h. Internally it minimises over the
// inverse motion G = T^-1, which moves the points onto the fixed reference surface, so the one
// SurfaceQuery (its BVH and the smooth surface) serves every iteration.
//
// Stages (docs/kinematics.md has the details and the failure modes):
//  1. start: the given pose, or principal axes of the points' covariance against the area-weighted
//     second moments of the reference tessellation, with every right-handed sign choice and optional
//     extra rolls about the long axis (multi-start on a subsample; the lowest trimmed RMS wins);
//  2. coarse ICP against the tangent planes of the nearest tessellation vertices (exact points and
//     normals of the smooth surface), robustly weighted;
//  3. point-to-plane ICP on the smooth surface: closest points by warm starts from the previous feet
//     (SurfaceQuery::closestPointsFrom), checked globally, robust weights (trimming + Tukey/Huber);
//  4. least squares on the frozen inlier set until the change of the transform is below tolerance.
//     With exact feet and normals the point-to-plane step is the Gauss-Newton step of the true
//     (signed) distances, so the result is a stationary point of the sum of squared distances of the
//     inliers.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "carpus/kinematics/rigid_transform.h"
#include "carpus/surface/closest_point.h"
#include "carpus/surface/error.h"

namespace carpus::kinematics {

/// Robust weight on the residuals scaled by the robust sigma (1.4826 * median |residual|).
enum class RobustLoss {
  None,   ///< weight 1 (trimming only)
  Huber,  ///< w = min(1, k sigma / |r|), k = lossTuning (default 1.345)
  Tukey,  ///< w = (1 - (r / (c sigma))^2)^2 for |r| < c sigma, else 0; c = lossTuning (default 4.685)
};

/// Which warm-started closest points are re-checked with a global query (SurfaceQuery::closestPoint).
enum class GlobalCheck {
  /// Points whose warm-start distance exceeds their distance to the nearest tessellation vertex (an
  /// upper bound on the true distance, the vertices lie on the smooth surface), or whose Newton
  /// refinement did not converge. Checked on the first smooth iteration, every `globalCheckInterval`
  /// iterations and at convergence.
  Suspicious,
  /// Every point, at the same moments (one global batch query each; exact, slower).
  All,
};

struct RegistrationOptions {
  // --- start
  /// Initial guess of T (x_points = T x_reference). Unset: principal-axes multi-start. Must be rigid
  /// (validateRigid), otherwise InvalidInput.
  std::optional<RigidTransform> initialTransform;
  /// Principal-axes starts: for each of the two directions of the long axis, `rollStarts` rotations
  /// about it, equally spaced over 360 degrees. 2 gives the 4 right-handed sign choices of the axes;
  /// 4 (default) adds the 90-degree rolls (second and third axes swapped, as partial scans often
  /// have them); >= 1.
  int rollStarts = 4;
  int startSamples = 300;     ///< points (evenly strided subsample) used to score each start
  int startIterations = 15;   ///< max coarse iterations per start before scoring (stops at convergence)
  /// Every distinct start solution whose score is within this factor of the best one is refined to
  /// the end (all stages); the lowest final trimmed RMS wins. 1 refines only the best start.
  double refineRatio = 1.5;

  // --- robust weighting
  double trimFraction = 0.9;  ///< trimmed ICP: the best fraction of the points is used, in (0, 1]
  RobustLoss loss = RobustLoss::Tukey;
  double lossTuning = 0;      ///< in robust sigmas; 0 = the standard constant of the loss (see RobustLoss)
  double minSigmaMm = 1e-3;   ///< floor of the robust sigma, mm
  /// Final least-squares set: points in the trimmed fraction with |residual| <= inlierCutoff * sigma.
  double inlierCutoff = 4.0;

  // --- iterations and convergence
  int maxCoarseIterations = 40;  ///< coarse ICP iterations (tessellation-vertex planes) after the starts
  int coarseSamples = 1500;      ///< points (evenly strided subsample) used by those coarse iterations
  int maxIterations = 50;        ///< smooth-surface iterations (robust + least-squares stages)
  /// Convergence: the last step rotates by less than rotationTolerance (rad) and moves the points'
  /// centroid by less than translationTolerance (mm).
  double rotationTolerance = 1e-7;
  double translationTolerance = 1e-6;
  GlobalCheck globalCheck = GlobalCheck::Suspicious;
  int globalCheckInterval = 8;  ///< smooth iterations between global checks (>= 1)

  // --- input checks
  /// InvalidInput when the points' robust radius (median distance to their coordinate-wise median)
  /// exceeds this multiple of the reference surface's (wrong units, wrong bone).
  double maxScaleRatio = 4.0;

  int threads = 0;  ///< 0 = all cores; results are identical for any thread count
};

struct RegistrationResult {
  RigidTransform transform;   ///< T: x_points = T x_reference
  double rmsMm = 0;           ///< RMS distance of the inliers to T(surface), mm (the trimmed RMS)
  double meanMm = 0;          ///< mean |distance| of the inliers, mm
  double maxMm = 0;           ///< max |distance| over the inliers, mm
  double inlierFraction = 0;  ///< inliers / points
  double sigmaMm = 0;         ///< robust sigma of the residuals at the end, mm
  int iterations = 0;         ///< smooth-surface iterations (stages 3 and 4)
  int coarseIterations = 0;   ///< coarse iterations of the chosen start (starts' scoring included)
  int globalQueries = 0;      ///< global closest-point queries made by the checks
  /// Success; NoConvergence after maxIterations (transform = last iterate); NumericalIssue when the
  /// points do not constrain all six degrees of freedom (e.g. a sphere, a flat or cylindrical patch:
  /// the unconstrained directions are left unchanged) or fewer than 6 inliers remain.
  Status status = Status::Success;
  std::string message;        ///< what went wrong when status != Success
  int startsTried = 0;        ///< 1 for a given initial transform
  int refinedStarts = 1;      ///< starts refined to the end (see refineRatio)
  /// Distinct local optima among the starts (solutions more than 2 degrees or 0.1 reference radii
  /// apart); 1 when all starts agreed.
  int distinctSolutions = 1;
  /// Trimmed RMS (mm; RMS of the best trimFraction of |residual|) of the chosen solution and of the best
  /// distinct other solution (0 when there is none). Refined solutions are scored on all points after
  /// refinement; the others on the start subsample after startIterations coarse iterations.
  double bestStartRmsMm = 0;
  double secondStartRmsMm = 0;
  /// secondStartRmsMm - bestStartRmsMm (mm; 0 when there is no distinct second solution).
  double ambiguityGapMm = 0;
  /// bestStartRmsMm / secondStartRmsMm in [0, 1]: near 1 two different poses fit about equally well
  /// (near-symmetric bone or scan, check the result); 0 when no start reached a distinct solution.
  double ambiguity = 0;
  /// Precision of the pose from the inliers' residuals, as if they were independent noise of their
  /// RMS (a lower bound where the surface model or the sampling errs systematically): standard
  /// deviation of the rotation about its least determined axis (degrees; that axis, unit, in the
  /// points' frame) and of the translation of the inliers' centroid along its least determined
  /// direction (mm). Infinite when the inliers do not constrain all six degrees of freedom; 0 when
  /// not computed (fewer than 6 inliers, or a perfect fit).
  double rotationSigmaDeg = 0;
  Eigen::Vector3d weakestRotationAxis = Eigen::Vector3d::Zero();
  double translationSigmaMm = 0;
  /// Signed distance of every point to T(surface), mm (positive outside), and the final inlier flags.
  Eigen::VectorXd residuals;
  std::vector<char> inliers;
};

class RegistrationReference;

/// Registers the reference surface to `points` (n x 3, mm): T with points ~ T(surface). Throws
/// InvalidInput for fewer than 6 points, a non-finite row (named, 0-based), invalid options, a
/// non-rigid initial transform, or points whose extent is more than maxScaleRatio times the surface's.
RegistrationResult registerSurface(const SurfaceQuery& reference, const Eigen::MatrixX3d& points,
                                   const RegistrationOptions& options = {});

/// The same with the per-surface preprocessing done once (registering one reference bone to many
/// scans: a motion series).
RegistrationResult registerSurface(const RegistrationReference& reference, const Eigen::MatrixX3d& points,
                                   const RegistrationOptions& options = {});

/// Per-surface data of the registration: a kd-tree over the SurfaceQuery's tessellation vertices (the
/// coarse stage and the global checks), the area-weighted centroid and covariance of the tessellation
/// (principal-axes starts) and its robust radius. Keeps a reference to `query`, which must outlive it.
/// Immutable after construction: registrations may run concurrently.
class RegistrationReference {
 public:
  explicit RegistrationReference(const SurfaceQuery& query);
  ~RegistrationReference();
  RegistrationReference(RegistrationReference&&) noexcept;
  RegistrationReference& operator=(RegistrationReference&&) noexcept;
  RegistrationReference(const RegistrationReference&) = delete;
  RegistrationReference& operator=(const RegistrationReference&) = delete;

  const SurfaceQuery& query() const;
  /// Median distance of the tessellation vertices to their coordinate-wise median, mm.
  double robustRadiusMm() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  friend RegistrationResult registerSurface(const RegistrationReference&, const Eigen::MatrixX3d&,
                                            const RegistrationOptions&);
};

}  // namespace carpus::kinematics

// Joint space between posed bones: distance maps (signed distance from every sample of bone A to
// the nearest of one or more other bones, on their exact surfaces, in double), contact regions
// (the part of A closer than a threshold: area, area-weighted centroid), the closest point pair
// of two bones, and the threshold that yields a target contact area. design.md 5, docs/analysis.md.
//
// Poses follow the kinematics convention (x_position = R x_reference + t). Bone B is queried in its
// own frame through poseB^-1 * poseA applied in double: one index per bone serves every pose, with
// no float transform in the loop (what Embree instancing gives, without its float round trip).
#pragma once

#include <Eigen/Core>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <vector>

#include "carpus/analysis/bone.h"
#include "carpus/kinematics/rigid_transform.h"

namespace carpus::analysis {

using kinematics::RigidTransform;

/// A bone in a pose.
struct PosedBone {
  const Bone* bone = nullptr;
  RigidTransform pose;
};

struct DistanceMapOptions {
  /// Distances beyond this (mm) are not refined and reported as +infinity ("far"). Infinity: all.
  double maxDistance = 5.0;
  /// Also the distance along A's outward normal to the nearest bone (ray cast on the exact surface).
  bool alongNormal = false;
  int threads = 0;  ///< 0 = all cores; results do not depend on it
  /// Warm starts along A's sample graph (and, through the map's closestSites, in the contact field
  /// and the closest pair). false: every query cold, the reference path; the answers are the same.
  bool warmStarts = true;
};

struct DistanceMap {
  Eigen::MatrixX3d points;     ///< A's samples in the world (posed) frame
  Eigen::MatrixX3d normals;    ///< their unit outward normals, world frame
  Eigen::VectorXd distance;    ///< signed distance to the nearest other bone, mm; < 0 inside it; +inf far
  Eigen::VectorXi nearest;     ///< index into `others` of the nearest bone, -1 when far
  Eigen::MatrixX3d closest;    ///< the closest point on that bone, world frame (the sample itself when far)
  Eigen::VectorXd normalDistance;  ///< with alongNormal: first hit along +normal (< 0: along -normal from inside); +inf none
  /// Smooth nearest bones: (quad, s, t) of the closest point on it (invalid when far or a mesh bone);
  /// warm starts of later queries near the same sample (contact field, closest pair). Empty when the
  /// map was computed without warm starts.
  std::vector<SurfacePoint> closestSites;
  int penetrating = 0;         ///< samples with distance < 0 (interpenetration)
  double maxDistance = 0;      ///< the cut-off used
};

/// Distance map of A (in poseA) against every bone of `others` (each in its pose). Throws
/// InvalidInput for an empty `others`, a null bone or maxDistance <= 0.
DistanceMap distanceMap(const PosedBone& A, const std::vector<PosedBone>& others, const DistanceMapOptions& options = {});

/// The region of A's sample triangles (world vertices V, faces F) where the per-vertex distance d,
/// linearly interpolated, is below `threshold`: triangles clipped at the iso-line.
struct ContactRegion {
  double threshold = 0;                                  ///< mm
  double area = 0;                                       ///< mm^2 (0: no contact)
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();    ///< area-weighted, world frame (0 when area is 0)
  double meanDistance = 0;                               ///< area-weighted mean distance over the region
};
/// Linear version: d interpolated linearly on each triangle (second order in the sample spacing).
/// Non-finite distances (far samples) count as farValue; threshold must be finite.
ContactRegion contactRegion(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& d,
                            double threshold, double farValue);

/// The threshold in [lo, hi] whose (linear) contact area equals targetArea (bisection to 1e-6 mm; the
/// area is non-decreasing in the threshold). std::nullopt when even hi gives less than the target.
std::optional<double> thresholdForArea(const Eigen::MatrixX3d& V, const Eigen::MatrixX3i& F, const Eigen::VectorXd& d,
                                       double targetArea, double farValue, double lo = 0, double hi = 3);

/// The distance field of a distance map over A's sample triangles, refined where it matters: on
/// every triangle the iso-line crosses, the exact distance at the three edge midpoints (points of
/// A's exact surface) makes d quadratic, and the triangle is clipped on a 4^3 sub-grid. The area is
/// that of the sample triangles (flat; their deficit is O(h^2) and ~1e-4 at the default sampling),
/// the iso-line error O(h^3). Midpoint distances are computed once and cached (not thread-safe:
/// one field per thread). Used by the batch; docs/analysis.md has the convergence table.
class ContactField {
 public:
  /// A against B (the map's only other bone) in their poses.
  ContactField(const PosedBone& A, const PosedBone& B, const DistanceMap& map);
  ~ContactField();
  ContactField(const ContactField&) = delete;
  ContactField& operator=(const ContactField&) = delete;
  ContactRegion region(double threshold) const;
  /// region(threshold).area, computed from cached sub-grid values (equal to rounding).
  double areaBelow(double threshold) const;
  /// Threshold in [lo, hi] whose area equals targetArea (bisection to 1e-6 mm); nullopt if unreachable.
  std::optional<double> thresholdForArea(double targetArea, double lo = 0, double hi = 3) const;
  int midpointQueries() const;  ///< exact distance queries made so far for edge midpoints

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Closest pair of points of two posed bones, refined from a distance map of A against B.
struct ClosestPair {
  double distance = std::numeric_limits<double>::infinity();  ///< mm; < 0: deepest sample inside B
  Eigen::Vector3d onA = Eigen::Vector3d::Zero(), onB = Eigen::Vector3d::Zero();  ///< world frame
  bool interpenetrating = false;
  bool refined = false;   ///< true: alternating projection between both exact surfaces converged
  int iterations = 0;
};
/// From the sample of `map` (A against B only) nearest to B: alternating closest-point projections
/// between the two exact surfaces (a local minimum of the surface-to-surface distance near the best
/// sample). With interpenetration, the deepest sample and its foot. Infinite distance when far.
ClosestPair closestPair(const PosedBone& A, const PosedBone& B, const DistanceMap& map);

}  // namespace carpus::analysis

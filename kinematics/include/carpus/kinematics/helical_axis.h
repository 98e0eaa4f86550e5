// Helical axis (finite screw) of a rigid motion, and the inverse map from a screw to the motion.
//
// Every rigid motion T = (R, t) is a rotation by `angle` about a line (the helical axis, direction n
// through the point q) followed by a translation of `translation` along n:
//   T x = R (x - q) + q + translation * n.
// Conventions (docs/kinematics.md): angle in [0, pi] (phi >= 0; the sense of rotation is carried by n,
// right-hand rule); translation = n . t may be negative.
#pragma once

#include <Eigen/Core>

#include "carpus/kinematics/rigid_transform.h"

namespace carpus::kinematics {

struct HelicalAxisOptions {
  /// Below this rotation angle the location of the axis is reported as undefined (axisDefined = false):
  /// the point q moves by |t_perp| / (2 sin(phi/2)), i.e. it is dominated by registration noise.
  double minAngleDegrees = 2.0;
};

/// Helical axis of a motion. No member is ever NaN or infinite.
struct HelicalAxis {
  double angle = 0.0;  ///< rotation angle phi, radians, in [0, pi]
  /// Unit direction n (right-hand rule with angle). For a rotation angle of 0 (to rounding) it is the
  /// direction of the translation (a pure translation is a screw of infinite pitch); (0, 0, 0) only for
  /// the identity motion. At exactly 180 degrees the sign follows rotationAngleAxis.
  Eigen::Vector3d axis = Eigen::Vector3d::Zero();
  double translation = 0.0;  ///< translation along the axis, n . t (mm); |t| for a pure translation
  /// Least-norm point on the axis (the foot of the perpendicular from the origin), mm. (0, 0, 0) when
  /// axisDefined is false.
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  /// True when angle >= minAngleDegrees (and angle > 0): only then is `point` meaningful.
  bool axisDefined = false;

  double angleDegrees() const { return radToDeg(angle); }
};

/// Helical axis of `motion`. angle = atan2(|w|, (tr R - 1)/2) with w the vector of the skew part of R;
/// the axis direction as in rotationAngleAxis (skew part up to 90 degrees, symmetric part
/// R + R^T - (tr R - 1) I above, so 180 degrees is exact); point q = (t_perp + cot(phi/2) n x t) / 2.
/// Throws InvalidInput for a motion with NaN/inf entries or a negative / non-finite minimum angle.
HelicalAxis helicalAxis(const RigidTransform& motion, const HelicalAxisOptions& options = {});

/// The point of the axis in the plane through `reference` perpendicular to the axis (the projection of
/// `reference` onto the axis), e.g. with reference = the bone centroid. (0, 0, 0) when !axisDefined.
Eigen::Vector3d axisPointNear(const HelicalAxis& axis, const Eigen::Vector3d& reference);

/// The motion of a screw: rotation by `angle` (radians, any sign; right-hand rule about `axis`) about the
/// line through `point` with direction `axis` (normalised here), then `translation` (mm) along the axis.
/// Throws InvalidInput for a zero or non-finite axis or non-finite point, angle or translation.
RigidTransform screwMotion(const Eigen::Vector3d& axis, const Eigen::Vector3d& point, double angle,
                           double translation);

/// screwMotion(axis.axis, axis.point, axis.angle, axis.translation); the identity when axis.axis is zero.
/// Exact inverse of helicalAxis when axisDefined; otherwise the rotation and the translation along the
/// axis are reproduced but the axis passes through the origin (the location was not reported).
RigidTransform screwMotion(const HelicalAxis& axis);

}  // namespace carpus::kinematics

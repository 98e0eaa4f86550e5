// Rigid transforms x' = R x + t (R a proper rotation, t in mm) and the operations on them that the
// kinematics layer needs: composition, inverse, validated 4x4 conversion, projection of a nearly rigid
// matrix to the nearest rotation, rotation angle/axis, interpolation (screw motion and slerp), and
// relative motion of two bones.
//
// Pose convention (docs/kinematics.md): the pose T of a bone in a position maps the bone's points in the
// reference scan to the same material points in that position, x_position = T x_reference.
#pragma once

#include <Eigen/Core>
#include <string>

namespace carpus::kinematics {

/// Default tolerance of the rigidity checks: max |R R^T - I| (entry-wise), |det R - 1| and the distance
/// of the last row of a 4x4 matrix from (0 0 0 1).
inline constexpr double kRigidTolerance = 1e-6;

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double degToRad(double degrees) { return degrees * (kPi / 180.0); }
inline constexpr double radToDeg(double radians) { return radians * (180.0 / kPi); }

/// A rigid transform x' = rotation * x + translation.
///
/// A plain value type: the members are NOT validated. Use fromMatrix4 / fromRotationTranslation for data
/// from outside (files, user input); compositions and inverses of valid transforms stay valid.
struct RigidTransform {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  static RigidTransform identity() { return {}; }

  /// Validated construction from a 4x4 homogeneous matrix [R t; 0 0 0 1]. Throws InvalidInput, the
  /// message starting with `context` (e.g. "Motion01.dat: bone sca") and naming the offending row
  /// (rows numbered from 1), when an entry is NaN/inf, the last row is not 0 0 0 1, R is not
  /// orthonormal (max |R R^T - I| > tolerance) or det R differs from 1 by more than tolerance.
  static RigidTransform fromMatrix4(const Eigen::Matrix4d& matrix, const std::string& context = "",
                                    double tolerance = kRigidTolerance);
  /// Validated construction from R and t (same checks as fromMatrix4 without the last row).
  static RigidTransform fromRotationTranslation(const Eigen::Matrix3d& rotation,
                                                const Eigen::Vector3d& translation,
                                                const std::string& context = "",
                                                double tolerance = kRigidTolerance);

  Eigen::Matrix4d toMatrix4() const;
  RigidTransform inverse() const;

  /// R p + t.
  Eigen::Vector3d apply(const Eigen::Vector3d& point) const;
  /// Applies the transform to every row of `points` (#P x 3). (A separate name, so that Eigen
  /// expressions passed to apply() are not ambiguous.)
  Eigen::MatrixX3d applyToRows(const Eigen::MatrixX3d& points) const;
  /// R v (directions, normals: no translation).
  Eigen::Vector3d applyToVector(const Eigen::Vector3d& vector) const;

  /// Rotation angle in radians, in [0, pi] (robust atan2 form, see rotationAngleAxis).
  double rotationAngle() const;
  /// Unit rotation axis (right-hand rule with rotationAngle); the zero vector when the rotation is the
  /// identity to rounding. At exactly 180 degrees see rotationAngleAxis for the sign rule.
  Eigen::Vector3d rotationAxis() const;

  /// Entry-wise comparison: |R - R'| <= rotationTolerance and |t - t'| <= translationTolerance.
  bool isApprox(const RigidTransform& other, double rotationTolerance = 1e-9,
                double translationTolerance = 1e-9) const;
};

/// Composition: (a * b) x = a(b(x)) (b first, then a).
RigidTransform operator*(const RigidTransform& a, const RigidTransform& b);

/// Checks R and t as fromRotationTranslation does; throws InvalidInput naming `context` and the row.
void validateRigid(const Eigen::Matrix3d& rotation, const Eigen::Vector3d& translation,
                   const std::string& context = "", double tolerance = kRigidTolerance);

/// Nearest rotation (Frobenius norm) to a 3x3 matrix, from its SVD M = U S V^T: U diag(1,1,det(U V^T)) V^T.
/// This is an explicit repair step for nearly rigid data (e.g. a rotation printed with 6 digits); it is
/// never applied silently. Throws InvalidInput (naming `context`) for NaN/inf entries or a matrix of
/// rank < 2, whose nearest rotation is not unique.
Eigen::Matrix3d nearestRotation(const Eigen::Matrix3d& matrix, const std::string& context = "");

/// Projects the upper-left 3x3 of a 4x4 matrix to the nearest rotation and keeps its translation.
/// Checks finiteness and the last row (0 0 0 1, within `tolerance`) as fromMatrix4 does; it does not
/// bound how far the 3x3 block was from a rotation (compare before projecting if that matters).
RigidTransform projectToRigid(const Eigen::Matrix4d& matrix, const std::string& context = "",
                              double tolerance = kRigidTolerance);

/// Rotation angle (radians, in [0, pi]) and unit axis, axis-angle convention of the right-hand rule.
///
/// angle = atan2(|w|, (tr R - 1) / 2) with w = (R32 - R23, R13 - R31, R21 - R12) / 2 = sin(angle) n,
/// accurate over the whole range. For angle <= 90 degrees the axis is w / |w|; above, it comes from the
/// symmetric part R + R^T - (tr R - 1) I = 2 (1 - cos angle) n n^T (its column of largest diagonal),
/// with the sign of w. When |w| <= 1e-12 and the angle is near 180 degrees (the sign is then not
/// determined by R), the sign rule is: the axis component of largest magnitude is positive (the first
/// such component on ties). When |w| <= 1e-12 and the angle is near 0, angle = 0 and axis = (0, 0, 0).
/// Assumes R is a rotation; no NaN check here.
struct AngleAxis {
  double angle = 0.0;                            ///< radians, [0, pi]
  Eigen::Vector3d axis = Eigen::Vector3d::Zero();  ///< unit, or zero for the identity
};
AngleAxis rotationAngleAxis(const Eigen::Matrix3d& rotation);

/// Rotation by `angle` (radians) about `axis` (Rodrigues). The axis is normalised; throws InvalidInput for
/// a zero or non-finite axis, or a non-finite angle.
Eigen::Matrix3d rotationFromAngleAxis(const Eigen::Vector3d& axis, double angle);

/// Screw linear interpolation (ScLERP): the motion from `from` to `to` with constant angular velocity
/// about, and constant translational velocity along, the helical axis of the relative motion
/// from^-1 * to. Returns from * exp(s log(from^-1 * to)); s = 0 gives `from`, s = 1 gives `to`; s outside
/// [0, 1] extrapolates along the same screw. For a relative rotation of exactly 180 degrees the axis sign
/// follows rotationAngleAxis (either direction is a shortest path).
RigidTransform sclerp(const RigidTransform& from, const RigidTransform& to, double s);

/// Rotation by spherical linear interpolation (R_from exp(s log(R_from^T R_to))) and translation by
/// linear interpolation ((1 - s) t_from + s t_to). Unlike sclerp, the path of the origin is a straight
/// line, not a helix.
RigidTransform slerpLinear(const RigidTransform& from, const RigidTransform& to, double s);

/// Twist coordinates: log of a rigid transform, T = exp([omega, v]), omega = angle * axis.
struct Twist {
  Eigen::Vector3d omega = Eigen::Vector3d::Zero();  ///< rotation vector (radians)
  Eigen::Vector3d v = Eigen::Vector3d::Zero();      ///< translational part (mm)
};
Twist logRigid(const RigidTransform& transform);
RigidTransform expTwist(const Twist& twist);

/// Pose of bone B relative to bone A in one position: A^-1 * B, with A and B the poses of the two bones
/// in that position (x_position = T x_reference). It maps B's reference coordinates to the coordinates in
/// which A stays at its reference placement; it is the identity in the reference position. It is also
/// the motion of B relative to A from the reference to that position, expressed in the reference scan's
/// coordinates with A held fixed.
RigidTransform relativePose(const RigidTransform& poseA, const RigidTransform& poseB);

/// Motion of B relative to A from position i to position j, with A held fixed (reference scan
/// coordinates): relativePose(A_j, B_j) * relativePose(A_i, B_i)^-1.
RigidTransform relativeMotion(const RigidTransform& poseA_i, const RigidTransform& poseB_i,
                              const RigidTransform& poseA_j, const RigidTransform& poseB_j);

/// A motion expressed in a frame: frame^-1 * motion * frame, where `frame` maps frame-local coordinates
/// to the coordinates of `motion` (its rotation columns are the frame axes, its translation the origin),
/// e.g. an anatomical or inertial frame of bone A in the reference scan.
RigidTransform expressInFrame(const RigidTransform& motion, const RigidTransform& frame);

}  // namespace carpus::kinematics

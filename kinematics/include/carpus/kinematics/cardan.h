// Cardan (Tait-Bryan) and Euler angle decompositions of a rotation in any of the 12 axis sequences, and
// the wrist joint angles (ISB convention) of a distal bone relative to the radius.
//
// Sequences are intrinsic (rotating axes), named by the axes in the order the rotations are applied:
// "zxy" means R = Rz(a1) Rx(a2) Ry(a3): first a1 about z, then a2 about the once-rotated x, then a3 about
// the twice-rotated y. Angles in radians, right-hand rule. (The same R read as extrinsic, fixed axes, is
// the reversed sequence with the angles reversed: Ry(a3) Rx(a2) Rz(a1) applied about fixed axes.)
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>

#include "carpus/kinematics/rigid_transform.h"

namespace carpus::kinematics {

/// Axis indices: 0 = x, 1 = y, 2 = z.
struct AxisSequence {
  std::array<int, 3> axes{2, 0, 1};
  bool isEuler() const { return axes[0] == axes[2]; }  ///< proper Euler (e.g. zxz) vs Cardan (e.g. zxy)
  std::string name() const;                             ///< e.g. "zxy"
};

/// Parses "xyz", "ZXY", "zxz", ... (three of x/y/z, case-insensitive, consecutive axes distinct).
/// Throws InvalidInput naming the string otherwise.
AxisSequence parseAxisSequence(const std::string& order);

/// The 12 sequences: xyz xzy yxz yzx zxy zyx (Cardan) then xyx xzx yxy yzy zxz zyz (Euler).
const std::array<std::string, 12>& allAxisSequences();

/// Rotation by `angle` (radians) about coordinate axis 0/1/2.
Eigen::Matrix3d elementaryRotation(int axis, double angle);

/// R = R_{a0}(angles[0]) R_{a1}(angles[1]) R_{a2}(angles[2]).
Eigen::Matrix3d composeRotation(const std::string& order, const Eigen::Vector3d& angles);
Eigen::Matrix3d composeRotation(const AxisSequence& order, const Eigen::Vector3d& angles);

struct CardanAngles {
  /// Radians, in sequence order. Ranges: first and third in (-pi, pi]; middle in [-pi/2, pi/2] for
  /// Cardan sequences, [0, pi] for Euler sequences.
  Eigen::Vector3d angles = Eigen::Vector3d::Zero();
  /// Gimbal lock: the middle angle is within the tolerance of +-90 degrees (Cardan) or of 0 / 180 degrees
  /// (Euler). Only the combination of the first and third angles is then determined; the split is
  /// deterministic: third angle = 0, the first carries the whole rotation about the first axis. The
  /// recomposed rotation matches the input to about the tolerance.
  bool gimbalLock = false;
};

/// Decomposes a rotation (assumed orthonormal, det +1; NaN/inf -> InvalidInput) in the given sequence.
CardanAngles decomposeRotation(const Eigen::Matrix3d& rotation, const std::string& order,
                               double gimbalLockTolerance = 1e-6);
CardanAngles decomposeRotation(const Eigen::Matrix3d& rotation, const AxisSequence& order,
                               double gimbalLockTolerance = 1e-6);

// ---- Wrist joint angles ----------------------------------------------------------------------------
//
// ISB recommendation (Wu et al. 2005, J Biomech 38:981) for the wrist, right-handed frames:
//   radius frame (proximal): X volar, Y proximal along the radius shaft, Z = X x Y (radial for a right
//   wrist); distal frame (e.g. capitate or third metacarpal): X volar, Y proximal along its long axis.
// Joint rotation R_joint = orientation of the distal frame in the radius frame, decomposed as the
// Cardan sequence "zxy": R_joint = Rz(flexion) Rx(deviation) Ry(axialRotation), i.e.
//   flexion (+) / extension (-)        about the radius frame's Z axis,
//   ulnar (+) / radial (-) deviation   about the floating axis (the once-rotated X, = Y_distal x Z_radius),
//   pronation (+) / supination (-)     about the distal frame's Y axis.
// These signs hold for a right wrist. A left wrist described with the same right-handed rule has Z
// pointing ulnarly; WristSide::Left negates deviation and axial rotation so that the signs keep their
// anatomical meaning (flexion is unchanged). Alternatively mirror left-wrist data (x -> -x) first.

enum class WristSide { Right, Left };

struct WristAngles {
  double flexion = 0.0;        ///< radians, + flexion, - extension
  double deviation = 0.0;      ///< radians, + ulnar, - radial
  double axialRotation = 0.0;  ///< radians, + pronation, - supination
  bool gimbalLock = false;     ///< deviation within the tolerance of +-90 degrees (see CardanAngles)
};

/// Wrist angles of a joint rotation (distal frame axes expressed in the radius frame).
WristAngles wristAngles(const Eigen::Matrix3d& jointRotation, WristSide side = WristSide::Right,
                        double gimbalLockTolerance = 1e-6);

/// Joint rotation from poses and frames: rotation of (radiusPose * radiusFrame)^-1 * (distalPose *
/// distalFrame). Poses map the reference scan to the position (x_pos = T x_ref); frames map frame-local
/// coordinates to reference-scan coordinates (columns = axes, translation = origin).
/// With distalFrame = radiusFrame this is the motion of the distal bone relative to the radius from the
/// reference to the position, expressed in the radius frame (zero angles in the reference position).
Eigen::Matrix3d jointRotation(const RigidTransform& radiusPose, const RigidTransform& distalPose,
                              const RigidTransform& radiusFrame, const RigidTransform& distalFrame);

/// wristAngles(jointRotation(radiusPose, distalPose, radiusFrame, distalFrame), side).
WristAngles wristAngles(const RigidTransform& radiusPose, const RigidTransform& distalPose,
                        const RigidTransform& radiusFrame, const RigidTransform& distalFrame,
                        WristSide side = WristSide::Right, double gimbalLockTolerance = 1e-6);

}  // namespace carpus::kinematics

#include "carpus/kinematics/cardan.h"

#include <cctype>
#include <cmath>

#include "carpus/surface/error.h"

namespace carpus::kinematics {

namespace {

// atan2 in (-pi, pi]: maps the -pi that atan2 returns for a -0.0 first argument to +pi.
double atan2Half(double y, double x) {
  const double a = std::atan2(y, x);
  return a <= -kPi ? kPi : a;
}

// Angle of a matrix that is (close to) an elementary rotation about axis i.
double elementaryAngle(const Eigen::Matrix3d& m, int i) {
  const int p = (i + 1) % 3, q = (i + 2) % 3;
  return atan2Half(m(q, p) - m(p, q), m(p, p) + m(q, q));
}

}  // namespace

std::string AxisSequence::name() const {
  std::string s;
  for (int a : axes) s += static_cast<char>('x' + a);
  return s;
}

AxisSequence parseAxisSequence(const std::string& order) {
  if (order.size() != 3)
    CARPUS_THROW_INPUT("axis sequence '", order, "': expected three of x, y, z (e.g. \"zxy\")");
  AxisSequence seq;
  for (int k = 0; k < 3; ++k) {
    const char c = static_cast<char>(std::tolower(static_cast<unsigned char>(order[static_cast<size_t>(k)])));
    if (c < 'x' || c > 'z')
      CARPUS_THROW_INPUT("axis sequence '", order, "': '", order[static_cast<size_t>(k)],
                         "' is not an axis (expected x, y or z)");
    seq.axes[static_cast<size_t>(k)] = c - 'x';
  }
  if (seq.axes[0] == seq.axes[1] || seq.axes[1] == seq.axes[2])
    CARPUS_THROW_INPUT("axis sequence '", order, "': consecutive axes must differ");
  return seq;
}

const std::array<std::string, 12>& allAxisSequences() {
  static const std::array<std::string, 12> all{"xyz", "xzy", "yxz", "yzx", "zxy", "zyx",
                                               "xyx", "xzx", "yxy", "yzy", "zxz", "zyz"};
  return all;
}

Eigen::Matrix3d elementaryRotation(int axis, double angle) {
  if (axis < 0 || axis > 2) CARPUS_THROW_INPUT("elementary rotation: axis ", axis, " (expected 0, 1 or 2)");
  const int p = (axis + 1) % 3, q = (axis + 2) % 3;
  const double c = std::cos(angle), s = std::sin(angle);
  Eigen::Matrix3d r = Eigen::Matrix3d::Zero();
  r(axis, axis) = 1.0;
  r(p, p) = c;
  r(q, q) = c;
  r(q, p) = s;
  r(p, q) = -s;
  return r;
}

Eigen::Matrix3d composeRotation(const AxisSequence& order, const Eigen::Vector3d& angles) {
  return elementaryRotation(order.axes[0], angles(0)) * elementaryRotation(order.axes[1], angles(1)) *
         elementaryRotation(order.axes[2], angles(2));
}

Eigen::Matrix3d composeRotation(const std::string& order, const Eigen::Vector3d& angles) {
  return composeRotation(parseAxisSequence(order), angles);
}

CardanAngles decomposeRotation(const Eigen::Matrix3d& r, const AxisSequence& order, double tolerance) {
  if (!r.allFinite()) CARPUS_THROW_INPUT("Cardan decomposition: the rotation has a non-finite entry");
  if (!std::isfinite(tolerance) || tolerance < 0.0)
    CARPUS_THROW_INPUT("Cardan decomposition: gimbal-lock tolerance ", tolerance,
                       " (expected a finite number >= 0)");
  const int i = order.axes[0], j = order.axes[1];
  // Parity of (i, j, k): +1 when j follows i cyclically (xyz, yzx, zxy, and xy-, yz-, zx- Euler).
  const double s = ((j - i + 3) % 3 == 1) ? 1.0 : -1.0;
  CardanAngles out;
  double a = 0.0, b = 0.0, c = 0.0;
  if (!order.isEuler()) {
    const int k = 3 - i - j;
    b = std::atan2(s * r(i, k), std::hypot(r(i, i), r(i, j)));
    out.gimbalLock = (0.5 * kPi - std::abs(b)) <= tolerance;
    if (!out.gimbalLock) {
      a = atan2Half(-s * r(j, k), r(k, k));
      c = atan2Half(-s * r(i, j), r(i, i));
    }
  } else {
    const int k = 3 - i - j;
    b = std::atan2(std::hypot(r(i, j), r(i, k)), r(i, i));
    out.gimbalLock = b <= tolerance || (kPi - b) <= tolerance;
    if (!out.gimbalLock) {
      a = atan2Half(r(j, i), -s * r(k, i));
      c = atan2Half(r(i, j), s * r(i, k));
    }
  }
  if (out.gimbalLock) {
    // Third angle 0: R ~ R_i(a) R_j(b), so R R_j(b)^T ~ R_i(a).
    c = 0.0;
    a = elementaryAngle(r * elementaryRotation(j, b).transpose(), i);
  }
  out.angles = Eigen::Vector3d(a, b, c);
  return out;
}

CardanAngles decomposeRotation(const Eigen::Matrix3d& rotation, const std::string& order, double tolerance) {
  return decomposeRotation(rotation, parseAxisSequence(order), tolerance);
}

WristAngles wristAngles(const Eigen::Matrix3d& jointRotation, WristSide side, double gimbalLockTolerance) {
  static const AxisSequence zxy = parseAxisSequence("zxy");
  const CardanAngles ca = decomposeRotation(jointRotation, zxy, gimbalLockTolerance);
  const double sign = side == WristSide::Right ? 1.0 : -1.0;
  WristAngles out;
  out.flexion = ca.angles(0);
  out.deviation = sign * ca.angles(1);
  out.axialRotation = sign * ca.angles(2);
  if (out.axialRotation == 0.0) out.axialRotation = 0.0;  // no -0.0
  out.gimbalLock = ca.gimbalLock;
  return out;
}

Eigen::Matrix3d jointRotation(const RigidTransform& radiusPose, const RigidTransform& distalPose,
                              const RigidTransform& radiusFrame, const RigidTransform& distalFrame) {
  return ((radiusPose * radiusFrame).inverse() * (distalPose * distalFrame)).rotation;
}

WristAngles wristAngles(const RigidTransform& radiusPose, const RigidTransform& distalPose,
                        const RigidTransform& radiusFrame, const RigidTransform& distalFrame, WristSide side,
                        double gimbalLockTolerance) {
  return wristAngles(jointRotation(radiusPose, distalPose, radiusFrame, distalFrame), side,
                     gimbalLockTolerance);
}

}  // namespace carpus::kinematics

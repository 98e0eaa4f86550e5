#include "carpus/kinematics/helical_axis.h"

#include <Eigen/Geometry>
#include <cmath>

#include "carpus/surface/error.h"

namespace carpus::kinematics {

HelicalAxis helicalAxis(const RigidTransform& motion, const HelicalAxisOptions& options) {
  if (!std::isfinite(options.minAngleDegrees) || options.minAngleDegrees < 0.0)
    CARPUS_THROW_INPUT("helical axis: minAngleDegrees is ", options.minAngleDegrees,
                       " (expected a finite number >= 0)");
  if (!motion.rotation.allFinite() || !motion.translation.allFinite())
    CARPUS_THROW_INPUT("helical axis: the motion has a non-finite entry");

  HelicalAxis out;
  const AngleAxis aa = rotationAngleAxis(motion.rotation);
  const Eigen::Vector3d& t = motion.translation;
  if (aa.axis.isZero(0.0)) {
    // No rotation (to rounding): a pure translation, axis along t, location undefined.
    const double len = t.norm();
    if (len > 0.0) {
      out.axis = t / len;
      out.translation = len;
    }
    return out;
  }
  out.angle = aa.angle;
  out.axis = aa.axis;
  out.translation = aa.axis.dot(t);
  out.axisDefined = aa.angle > 0.0 && aa.angle >= degToRad(options.minAngleDegrees);
  if (out.axisDefined) {
    const Eigen::Vector3d& n = out.axis;
    const Eigen::Vector3d tPerp = t - out.translation * n;
    const double half = 0.5 * aa.angle;
    const double cotHalf = std::cos(half) / std::sin(half);
    out.point = 0.5 * (tPerp + cotHalf * n.cross(tPerp));
    out.point -= n.dot(out.point) * n;  // exactly perpendicular to n (removes rounding)
  }
  return out;
}

Eigen::Vector3d axisPointNear(const HelicalAxis& axis, const Eigen::Vector3d& reference) {
  if (!axis.axisDefined) return Eigen::Vector3d::Zero();
  if (!reference.allFinite()) CARPUS_THROW_INPUT("helical axis: reference point has a non-finite component");
  return axis.point + axis.axis.dot(reference - axis.point) * axis.axis;
}

RigidTransform screwMotion(const Eigen::Vector3d& axis, const Eigen::Vector3d& point, double angle,
                           double translation) {
  if (!point.allFinite()) CARPUS_THROW_INPUT("screw motion: axis point has a non-finite component");
  if (!std::isfinite(translation))
    CARPUS_THROW_INPUT("screw motion: translation is ", translation, " (expected a finite number)");
  const Eigen::Matrix3d r = rotationFromAngleAxis(axis, angle);  // checks axis and angle
  const Eigen::Vector3d n = axis.normalized();
  return RigidTransform{r, point - r * point + translation * n};
}

RigidTransform screwMotion(const HelicalAxis& axis) {
  if (axis.axis.isZero(0.0)) return RigidTransform::identity();
  return screwMotion(axis.axis, axis.point, axis.angle, axis.translation);
}

}  // namespace carpus::kinematics

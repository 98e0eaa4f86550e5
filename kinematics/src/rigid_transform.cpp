#include "carpus/kinematics/rigid_transform.h"

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <cmath>

#include "carpus/surface/error.h"

namespace carpus::kinematics {

namespace {

std::string prefix(const std::string& context) { return context.empty() ? std::string() : context + ": "; }

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d k;
  k << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return k;
}

// Rotation exp([omega]) and the matrix V(omega) with exp([omega, v]) = (exp([omega]), V v).
void expRotationAndV(const Eigen::Vector3d& omega, Eigen::Matrix3d& r, Eigen::Matrix3d& vmat) {
  const double theta = omega.norm();
  const Eigen::Matrix3d w = skew(omega);
  const Eigen::Matrix3d i = Eigen::Matrix3d::Identity();
  if (theta < 1e-8) {
    // Series to third order: the neglected terms are below 1e-24 relative.
    r = i + w + 0.5 * (w * w);
    vmat = i + 0.5 * w + (1.0 / 6.0) * (w * w);
    return;
  }
  const Eigen::Matrix3d n = w / theta;  // skew of the unit axis
  const double s = std::sin(theta);
  const double h = std::sin(0.5 * theta);
  const double oneMinusCos = 2.0 * h * h;
  r = i + s * n + oneMinusCos * (n * n);
  const double a = oneMinusCos / theta;
  const double t2 = theta * theta;
  const double b = theta < 1e-3 ? t2 / 6.0 - t2 * t2 / 120.0 + t2 * t2 * t2 / 5040.0 : 1.0 - s / theta;
  vmat = i + a * n + b * (n * n);
}

// V(omega)^-1 = I - (theta/2) N + (1 - (theta/2) cot(theta/2)) N^2, N the skew of the unit axis.
Eigen::Matrix3d vInverse(const Eigen::Vector3d& omega) {
  const double theta = omega.norm();
  const Eigen::Matrix3d w = skew(omega);
  const Eigen::Matrix3d i = Eigen::Matrix3d::Identity();
  if (theta < 1e-8) return i - 0.5 * w + (1.0 / 12.0) * (w * w);
  const Eigen::Matrix3d n = w / theta;
  const double t2 = theta * theta;
  const double c2 = theta < 1e-3 ? t2 / 12.0 + t2 * t2 / 720.0 + t2 * t2 * t2 / 30240.0
                                 : 1.0 - 0.5 * theta * std::cos(0.5 * theta) / std::sin(0.5 * theta);
  return i - 0.5 * theta * n + c2 * (n * n);
}

// Rotation vector (angle * axis) of a rotation, accurate near 0 and 180 degrees.
Eigen::Vector3d rotationVector(const Eigen::Matrix3d& r) {
  const Eigen::Vector3d w = 0.5 * Eigen::Vector3d(r(2, 1) - r(1, 2), r(0, 2) - r(2, 0), r(1, 0) - r(0, 1));
  const double s = w.norm();
  const double c = 0.5 * (r.trace() - 1.0);
  if (c >= 0.0) {
    if (s == 0.0) return Eigen::Vector3d::Zero();
    return (std::atan2(s, c) / s) * w;  // ratio -> 1 as s -> 0
  }
  const AngleAxis aa = rotationAngleAxis(r);
  return aa.angle * aa.axis;
}

}  // namespace

void validateRigid(const Eigen::Matrix3d& rotation, const Eigen::Vector3d& translation,
                   const std::string& context, double tolerance) {
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j)
      if (!std::isfinite(rotation(i, j)))
        CARPUS_THROW_INPUT(prefix(context), "row ", i + 1, ", column ", j + 1, " is ", rotation(i, j),
                           " (expected a finite number)");
    if (!std::isfinite(translation(i)))
      CARPUS_THROW_INPUT(prefix(context), "row ", i + 1, ", column 4 (translation) is ", translation(i),
                         " (expected a finite number)");
  }
  const Eigen::Matrix3d e = rotation * rotation.transpose() - Eigen::Matrix3d::Identity();
  int worstI = 0, worstJ = 0;
  double worst = 0.0;
  for (int i = 0; i < 3; ++i)
    for (int j = i; j < 3; ++j)
      if (std::abs(e(i, j)) > worst) {
        worst = std::abs(e(i, j));
        worstI = i;
        worstJ = j;
      }
  if (worst > tolerance) {
    if (worstI == worstJ)
      CARPUS_THROW_INPUT(prefix(context), "rotation is not orthonormal: row ", worstI + 1,
                         " has squared length ", e(worstI, worstI) + 1.0, " (max |R R^T - I| = ", worst,
                         " > tolerance ", tolerance, ")");
    CARPUS_THROW_INPUT(prefix(context), "rotation is not orthonormal: rows ", worstI + 1, " and ",
                       worstJ + 1, " have dot product ", e(worstI, worstJ), " (max |R R^T - I| = ", worst,
                       " > tolerance ", tolerance, ")");
  }
  const double det = rotation.determinant();
  if (std::abs(det - 1.0) > tolerance)
    CARPUS_THROW_INPUT(prefix(context), "rotation has determinant ", det, " (expected 1 within ", tolerance,
                       det < 0.0 ? "; the matrix is a reflection)" : ")");
}

RigidTransform RigidTransform::fromMatrix4(const Eigen::Matrix4d& matrix, const std::string& context,
                                           double tolerance) {
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      if (!std::isfinite(matrix(i, j)))
        CARPUS_THROW_INPUT(prefix(context), "row ", i + 1, ", column ", j + 1, " is ", matrix(i, j),
                           " (expected a finite number)");
  const Eigen::RowVector4d last = matrix.row(3);
  const Eigen::RowVector4d expected(0.0, 0.0, 0.0, 1.0);
  if ((last - expected).cwiseAbs().maxCoeff() > tolerance)
    CARPUS_THROW_INPUT(prefix(context), "row 4 is (", last(0), " ", last(1), " ", last(2), " ", last(3),
                       "), expected (0 0 0 1)");
  return fromRotationTranslation(matrix.topLeftCorner<3, 3>(), matrix.topRightCorner<3, 1>(), context,
                                 tolerance);
}

RigidTransform RigidTransform::fromRotationTranslation(const Eigen::Matrix3d& rotation,
                                                       const Eigen::Vector3d& translation,
                                                       const std::string& context, double tolerance) {
  validateRigid(rotation, translation, context, tolerance);
  return RigidTransform{rotation, translation};
}

Eigen::Matrix4d RigidTransform::toMatrix4() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = rotation;
  m.topRightCorner<3, 1>() = translation;
  return m;
}

RigidTransform RigidTransform::inverse() const {
  const Eigen::Matrix3d rt = rotation.transpose();
  return RigidTransform{rt, -(rt * translation)};
}

Eigen::Vector3d RigidTransform::apply(const Eigen::Vector3d& point) const {
  return rotation * point + translation;
}

Eigen::MatrixX3d RigidTransform::applyToRows(const Eigen::MatrixX3d& points) const {
  Eigen::MatrixX3d out = points * rotation.transpose();
  out.rowwise() += translation.transpose();
  return out;
}

Eigen::Vector3d RigidTransform::applyToVector(const Eigen::Vector3d& vector) const { return rotation * vector; }

double RigidTransform::rotationAngle() const { return rotationAngleAxis(rotation).angle; }

Eigen::Vector3d RigidTransform::rotationAxis() const { return rotationAngleAxis(rotation).axis; }

bool RigidTransform::isApprox(const RigidTransform& other, double rotationTolerance,
                              double translationTolerance) const {
  return (rotation - other.rotation).cwiseAbs().maxCoeff() <= rotationTolerance &&
         (translation - other.translation).cwiseAbs().maxCoeff() <= translationTolerance;
}

RigidTransform operator*(const RigidTransform& a, const RigidTransform& b) {
  return RigidTransform{a.rotation * b.rotation, a.rotation * b.translation + a.translation};
}

Eigen::Matrix3d nearestRotation(const Eigen::Matrix3d& matrix, const std::string& context) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      if (!std::isfinite(matrix(i, j)))
        CARPUS_THROW_INPUT(prefix(context), "row ", i + 1, ", column ", j + 1, " is ", matrix(i, j),
                           " (expected a finite number)");
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(matrix, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d sv = svd.singularValues();  // decreasing
  if (!(sv(0) > 0.0) || sv(1) <= 1e-12 * sv(0))
    CARPUS_THROW_INPUT(prefix(context), "matrix has rank < 2 (singular values ", sv(0), ", ", sv(1), ", ",
                       sv(2), "); its nearest rotation is not unique");
  const Eigen::Matrix3d u = svd.matrixU();
  const Eigen::Matrix3d v = svd.matrixV();
  Eigen::Vector3d d(1.0, 1.0, (u * v.transpose()).determinant() < 0.0 ? -1.0 : 1.0);
  return u * d.asDiagonal() * v.transpose();
}

RigidTransform projectToRigid(const Eigen::Matrix4d& matrix, const std::string& context, double tolerance) {
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      if (!std::isfinite(matrix(i, j)))
        CARPUS_THROW_INPUT(prefix(context), "row ", i + 1, ", column ", j + 1, " is ", matrix(i, j),
                           " (expected a finite number)");
  const Eigen::RowVector4d last = matrix.row(3);
  if ((last - Eigen::RowVector4d(0.0, 0.0, 0.0, 1.0)).cwiseAbs().maxCoeff() > tolerance)
    CARPUS_THROW_INPUT(prefix(context), "row 4 is (", last(0), " ", last(1), " ", last(2), " ", last(3),
                       "), expected (0 0 0 1)");
  return RigidTransform{nearestRotation(matrix.topLeftCorner<3, 3>(), context),
                        matrix.topRightCorner<3, 1>()};
}

AngleAxis rotationAngleAxis(const Eigen::Matrix3d& r) {
  const Eigen::Vector3d w = 0.5 * Eigen::Vector3d(r(2, 1) - r(1, 2), r(0, 2) - r(2, 0), r(1, 0) - r(0, 1));
  const double s = w.norm();
  const double c = 0.5 * (r.trace() - 1.0);
  constexpr double kTiny = 1e-12;
  AngleAxis out;
  if (c >= 0.0) {
    if (s <= kTiny) return out;  // identity to rounding
    out.angle = std::atan2(s, c);
    out.axis = w / s;
    return out;
  }
  out.angle = std::atan2(s, c);
  // Symmetric part: R + R^T - 2c I = 2 (1 - c) n n^T; its largest diagonal entry is >= 2(1 - c)/3 > 0.
  const Eigen::Matrix3d sym = r + r.transpose() - 2.0 * c * Eigen::Matrix3d::Identity();
  Eigen::Index k = 0;
  sym.diagonal().maxCoeff(&k);
  Eigen::Vector3d n = sym.col(k).normalized();
  if (s > kTiny) {
    if (n.dot(w) < 0.0) n = -n;
  } else {
    Eigen::Index m = 0;
    n.cwiseAbs().maxCoeff(&m);  // first index of the largest magnitude
    if (n(m) < 0.0) n = -n;
  }
  out.axis = n;
  return out;
}

Eigen::Matrix3d rotationFromAngleAxis(const Eigen::Vector3d& axis, double angle) {
  if (!std::isfinite(angle)) CARPUS_THROW_INPUT("rotation angle is ", angle, " (expected a finite number)");
  if (!axis.allFinite()) CARPUS_THROW_INPUT("rotation axis has a non-finite component");
  const double len = axis.norm();
  if (!(len > 0.0)) CARPUS_THROW_INPUT("rotation axis is the zero vector");
  const Eigen::Matrix3d n = skew(axis / len);
  const double h = std::sin(0.5 * angle);
  return Eigen::Matrix3d::Identity() + std::sin(angle) * n + (2.0 * h * h) * (n * n);
}

Twist logRigid(const RigidTransform& transform) {
  Twist out;
  out.omega = rotationVector(transform.rotation);
  out.v = vInverse(out.omega) * transform.translation;
  return out;
}

RigidTransform expTwist(const Twist& twist) {
  Eigen::Matrix3d r, vmat;
  expRotationAndV(twist.omega, r, vmat);
  return RigidTransform{r, vmat * twist.v};
}

RigidTransform sclerp(const RigidTransform& from, const RigidTransform& to, double s) {
  Twist xi = logRigid(from.inverse() * to);
  xi.omega *= s;
  xi.v *= s;
  return from * expTwist(xi);
}

RigidTransform slerpLinear(const RigidTransform& from, const RigidTransform& to, double s) {
  const Eigen::Vector3d omega = rotationVector(from.rotation.transpose() * to.rotation);
  Eigen::Matrix3d r, vmat;
  expRotationAndV(s * omega, r, vmat);
  return RigidTransform{from.rotation * r, (1.0 - s) * from.translation + s * to.translation};
}

RigidTransform relativePose(const RigidTransform& poseA, const RigidTransform& poseB) {
  return poseA.inverse() * poseB;
}

RigidTransform relativeMotion(const RigidTransform& poseA_i, const RigidTransform& poseB_i,
                              const RigidTransform& poseA_j, const RigidTransform& poseB_j) {
  return relativePose(poseA_j, poseB_j) * relativePose(poseA_i, poseB_i).inverse();
}

RigidTransform expressInFrame(const RigidTransform& motion, const RigidTransform& frame) {
  return frame.inverse() * motion * frame;
}

}  // namespace carpus::kinematics

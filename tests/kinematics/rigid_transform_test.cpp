#include "carpus/kinematics/rigid_transform.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <random>

#include "carpus/kinematics/helical_axis.h"
#include "carpus/surface/error.h"

namespace ck = carpus::kinematics;
using ::testing::AllOf;
using ::testing::HasSubstr;

namespace {

Eigen::Vector3d randomUnit(std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  Eigen::Vector3d v(g(rng), g(rng), g(rng));
  return v.normalized();
}

ck::RigidTransform randomRigid(std::mt19937& rng, double maxAngle = ck::kPi) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::uniform_real_distribution<double> t(-50.0, 50.0);
  return ck::RigidTransform{ck::rotationFromAngleAxis(randomUnit(rng), maxAngle * u(rng)),
                            Eigen::Vector3d(t(rng), t(rng), t(rng))};
}

template <typename Fn>
std::string messageOf(Fn&& fn) {
  try {
    fn();
  } catch (const carpus::InvalidInput& e) {
    return e.what();
  }
  return "(no exception)";
}

}  // namespace

TEST(RigidTransform, IdentityComposeInverseApply) {
  std::mt19937 rng(1);
  const ck::RigidTransform a = randomRigid(rng), b = randomRigid(rng);
  const Eigen::Vector3d p(1.5, -2.0, 30.0);
  EXPECT_TRUE((a * b).apply(p).isApprox(a.apply(b.apply(p)), 1e-14));
  EXPECT_TRUE((a * a.inverse()).isApprox(ck::RigidTransform::identity(), 1e-14, 1e-12));
  EXPECT_TRUE((a.inverse() * a).isApprox(ck::RigidTransform::identity(), 1e-14, 1e-12));
  EXPECT_TRUE(ck::RigidTransform::identity().apply(p).isApprox(p, 0.0));
  const Eigen::Vector4d h = a.toMatrix4() * p.homogeneous();
  EXPECT_NEAR((h.head<3>() - a.apply(p)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((a.applyToVector(p) - a.rotation * p).norm(), 0.0, 0.0);

  Eigen::MatrixX3d pts(3, 3);
  pts << 1, 2, 3, -4, 5, -6, 0.5, 0.25, 10;
  const Eigen::MatrixX3d moved = a.applyToRows(pts);
  ASSERT_EQ(moved.rows(), 3);
  for (int i = 0; i < 3; ++i)
    EXPECT_NEAR((moved.row(i).transpose() - a.apply(Eigen::Vector3d(pts.row(i).transpose()))).norm(), 0.0, 1e-12);
}

TEST(RigidTransform, Matrix4RoundTrip) {
  std::mt19937 rng(2);
  const ck::RigidTransform a = randomRigid(rng);
  const Eigen::Matrix4d m = a.toMatrix4();
  EXPECT_EQ(m.row(3), Eigen::RowVector4d(0, 0, 0, 1));
  const ck::RigidTransform b = ck::RigidTransform::fromMatrix4(m, "ctx");
  EXPECT_TRUE(b.isApprox(a, 0.0, 0.0));
}

TEST(RigidTransform, FromMatrix4RejectsNonRigidNanAndBadLastRow) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m(1, 1) = 1.01;  // row 2 stretched
  EXPECT_THAT(messageOf([&] { ck::RigidTransform::fromMatrix4(m, "Motion01.dat: bone sca"); }),
              AllOf(HasSubstr("Motion01.dat: bone sca: "), HasSubstr("not orthonormal"), HasSubstr("row 2")));

  m = Eigen::Matrix4d::Identity();
  m(0, 1) = 0.01;
  EXPECT_THAT(messageOf([&] { ck::RigidTransform::fromMatrix4(m, "T"); }),
              AllOf(HasSubstr("T: rotation is not orthonormal: rows 1 and 2")));

  m = Eigen::Matrix4d::Identity();
  m(1, 2) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(messageOf([&] { ck::RigidTransform::fromMatrix4(m, "Motion01.dat: bone sca"); }),
              AllOf(HasSubstr("Motion01.dat: bone sca: row 2, column 3 is nan")));

  m = Eigen::Matrix4d::Identity();
  m(2, 3) = std::numeric_limits<double>::infinity();
  EXPECT_THAT(messageOf([&] { ck::RigidTransform::fromMatrix4(m, "x"); }), HasSubstr("row 3, column 4 is inf"));

  m = Eigen::Matrix4d::Identity();
  m(3, 0) = 0.5;
  EXPECT_THAT(messageOf([&] { ck::RigidTransform::fromMatrix4(m, "pose p1"); }),
              AllOf(HasSubstr("pose p1: row 4 is (0.5 0 0 1)"), HasSubstr("expected (0 0 0 1)")));

  m = Eigen::Matrix4d::Identity();
  m(2, 2) = -1.0;  // reflection: orthonormal, det -1
  EXPECT_THAT(messageOf([&] { ck::RigidTransform::fromMatrix4(m, "r"); }),
              AllOf(HasSubstr("determinant -1"), HasSubstr("reflection")));

  // Within tolerance passes; the tolerance is a parameter.
  m = Eigen::Matrix4d::Identity();
  m(0, 0) = 1.0 + 1e-8;
  EXPECT_NO_THROW(ck::RigidTransform::fromMatrix4(m));
  EXPECT_THROW(ck::RigidTransform::fromMatrix4(m, "", 1e-9), carpus::InvalidInput);
}

TEST(RigidTransform, NearestRotationProjectsNoisyMatrix) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> noise(-1e-4, 1e-4);
  const Eigen::Matrix3d r = randomRigid(rng).rotation;
  Eigen::Matrix3d noisy = r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) noisy(i, j) += noise(rng);
  const Eigen::Matrix3d p = ck::nearestRotation(noisy);
  EXPECT_LT((p * p.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_NEAR(p.determinant(), 1.0, 1e-14);
  EXPECT_LT((p - r).cwiseAbs().maxCoeff(), 3e-4);
  // Nearest: no worse than the original rotation.
  EXPECT_LE((p - noisy).norm(), (r - noisy).norm() + 1e-15);
  // A rotation is its own projection.
  EXPECT_LT((ck::nearestRotation(r) - r).cwiseAbs().maxCoeff(), 1e-14);
  // A reflection-contaminated matrix still gives a proper rotation.
  EXPECT_NEAR(ck::nearestRotation(Eigen::Vector3d(1, 1, -1).asDiagonal().toDenseMatrix()).determinant(), 1.0,
              1e-14);

  EXPECT_THAT(messageOf([] { ck::nearestRotation(Eigen::Matrix3d::Zero(), "M"); }),
              AllOf(HasSubstr("M: "), HasSubstr("rank < 2")));
  Eigen::Matrix3d bad = Eigen::Matrix3d::Identity();
  bad(0, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(messageOf([&] { ck::nearestRotation(bad, "M"); }), HasSubstr("M: row 1, column 1 is nan"));

  Eigen::Matrix4d m4 = Eigen::Matrix4d::Identity();
  m4.topLeftCorner<3, 3>() = noisy;
  m4.topRightCorner<3, 1>() = Eigen::Vector3d(1, 2, 3);
  EXPECT_THROW(ck::RigidTransform::fromMatrix4(m4, "", 1e-6), carpus::InvalidInput);
  const ck::RigidTransform projected = ck::projectToRigid(m4, "ctx");
  EXPECT_TRUE(projected.rotation.isApprox(p, 1e-14));
  EXPECT_EQ(projected.translation, Eigen::Vector3d(1, 2, 3));
}

TEST(RigidTransform, AngleAxisClosedForm) {
  const Eigen::Vector3d n = Eigen::Vector3d(1, 2, 3).normalized();
  for (double deg : {0.01, 1.0, 45.0, 90.0, 135.0, 179.0, 179.9, 179.999999}) {
    const double phi = ck::degToRad(deg);
    const ck::AngleAxis aa = ck::rotationAngleAxis(ck::rotationFromAngleAxis(n, phi));
    EXPECT_NEAR(aa.angle, phi, 1e-12) << deg;
    EXPECT_NEAR((aa.axis - n).norm(), 0.0, 1e-9) << deg;
  }
  // Negative angle: same rotation as +angle about -n.
  const ck::AngleAxis neg = ck::rotationAngleAxis(ck::rotationFromAngleAxis(n, -0.5));
  EXPECT_NEAR(neg.angle, 0.5, 1e-14);
  EXPECT_NEAR((neg.axis + n).norm(), 0.0, 1e-14);
  // Identity: angle 0, axis zero (no NaN).
  const ck::AngleAxis id = ck::rotationAngleAxis(Eigen::Matrix3d::Identity());
  EXPECT_EQ(id.angle, 0.0);
  EXPECT_EQ(id.axis, Eigen::Vector3d::Zero());
  // Exactly 180 degrees: symmetric matrix, the largest axis component comes out positive.
  const Eigen::Vector3d m(0.2, -0.9, 0.3);
  const Eigen::Matrix3d half = 2.0 * m.normalized() * m.normalized().transpose() - Eigen::Matrix3d::Identity();
  const ck::AngleAxis h = ck::rotationAngleAxis(half);
  EXPECT_NEAR(h.angle, ck::kPi, 1e-15);
  EXPECT_NEAR((h.axis + m.normalized()).norm(), 0.0, 1e-15);
  EXPECT_GT(h.axis.y(), 0.0);

  ck::RigidTransform t{ck::rotationFromAngleAxis(n, 0.3), Eigen::Vector3d::Zero()};
  EXPECT_NEAR(t.rotationAngle(), 0.3, 1e-15);
  EXPECT_NEAR((t.rotationAxis() - n).norm(), 0.0, 1e-14);

  EXPECT_THROW(ck::rotationFromAngleAxis(Eigen::Vector3d::Zero(), 1.0), carpus::InvalidInput);
  EXPECT_THROW(ck::rotationFromAngleAxis(n, std::numeric_limits<double>::quiet_NaN()), carpus::InvalidInput);
}

TEST(RigidTransform, LogExpRoundTrip) {
  std::mt19937 rng(4);
  for (int k = 0; k < 200; ++k) {
    const ck::RigidTransform t = randomRigid(rng);
    EXPECT_TRUE(ck::expTwist(ck::logRigid(t)).isApprox(t, 1e-12, 1e-10)) << k;
  }
  const Eigen::Vector3d n = Eigen::Vector3d(-1, 0.5, 2).normalized();
  for (double phi : {0.0, 1e-14, 1e-9, 1e-5, 1e-3, 0.5, 3.0, ck::kPi - 1e-9}) {
    const ck::RigidTransform t{ck::rotationFromAngleAxis(n, phi), Eigen::Vector3d(3, -4, 5)};
    const ck::Twist xi = ck::logRigid(t);
    EXPECT_TRUE(xi.omega.allFinite() && xi.v.allFinite());
    EXPECT_NEAR(xi.omega.norm(), phi, 1e-12);
    EXPECT_TRUE(ck::expTwist(xi).isApprox(t, 1e-12, 1e-10)) << phi;
  }
}

TEST(RigidTransform, SclerpFollowsTheScrew) {
  std::mt19937 rng(5);
  const Eigen::Vector3d n = Eigen::Vector3d(0.3, -0.4, 0.8).normalized();
  const Eigen::Vector3d q(12.0, -3.0, 40.0);
  const double phi = ck::degToRad(70.0), d = 4.0;
  const ck::RigidTransform from = randomRigid(rng);
  const ck::RigidTransform to = from * ck::screwMotion(n, q, phi, d);
  EXPECT_TRUE(ck::sclerp(from, to, 0.0).isApprox(from, 1e-12, 1e-10));
  EXPECT_TRUE(ck::sclerp(from, to, 1.0).isApprox(to, 1e-12, 1e-10));
  // Midpoint: half the angle and half the translation about the same axis.
  const ck::RigidTransform mid = ck::sclerp(from, to, 0.5);
  EXPECT_TRUE(mid.isApprox(from * ck::screwMotion(n, q, 0.5 * phi, 0.5 * d), 1e-12, 1e-10));
  const ck::HelicalAxis h = ck::helicalAxis(from.inverse() * mid);
  EXPECT_NEAR(h.angle, 0.5 * phi, 1e-12);
  EXPECT_NEAR(h.translation, 0.5 * d, 1e-10);
  EXPECT_NEAR((h.axis - n).norm(), 0.0, 1e-12);
  EXPECT_NEAR((h.point - (q - n.dot(q) * n)).norm(), 0.0, 1e-9);
  // Constant velocity: equal steps give equal relative motions.
  const ck::RigidTransform a = ck::sclerp(from, to, 0.2), b = ck::sclerp(from, to, 0.45),
                           c = ck::sclerp(from, to, 0.7);
  EXPECT_TRUE((a.inverse() * b).isApprox(b.inverse() * c, 1e-12, 1e-10));
  // A point on the screw axis (in from's body coordinates) moves along the axis only.
  const Eigen::Vector3d onAxis = q + 7.0 * n;
  const Eigen::Vector3d moved = from.inverse().apply(mid.apply(onAxis));
  EXPECT_NEAR((moved - (onAxis + 0.5 * d * n)).norm(), 0.0, 1e-10);
}

TEST(RigidTransform, SlerpLinearInterpolatesRotationAndTranslationSeparately) {
  const Eigen::Vector3d n = Eigen::Vector3d(1, 1, 0).normalized();
  const ck::RigidTransform from{Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, 0)};
  const ck::RigidTransform to{ck::rotationFromAngleAxis(n, 1.2), Eigen::Vector3d(10, -20, 4)};
  const ck::RigidTransform mid = ck::slerpLinear(from, to, 0.5);
  EXPECT_TRUE(mid.rotation.isApprox(ck::rotationFromAngleAxis(n, 0.6), 1e-14));
  EXPECT_TRUE(mid.translation.isApprox(Eigen::Vector3d(5, -10, 2), 1e-14));
  EXPECT_TRUE(ck::slerpLinear(from, to, 1.0).isApprox(to, 1e-13, 1e-12));
  // Differs from sclerp for a screw whose axis does not pass through the origin.
  EXPECT_FALSE(ck::sclerp(from, to, 0.5).isApprox(mid, 1e-6, 1e-6));
}

TEST(RigidTransform, RelativePoseAndMotion) {
  std::mt19937 rng(6);
  // Bone A moves arbitrarily; B moves with A plus a known motion M_j relative to A (reference coords).
  const ck::RigidTransform aI = randomRigid(rng), aJ = randomRigid(rng);
  const ck::RigidTransform mI = randomRigid(rng, 0.3), mJ = randomRigid(rng, 0.3);
  const ck::RigidTransform bI = aI * mI, bJ = aJ * mJ;
  EXPECT_TRUE(ck::relativePose(aJ, bJ).isApprox(mJ, 1e-12, 1e-10));
  EXPECT_TRUE(ck::relativeMotion(aI, bI, aJ, bJ).isApprox(mJ * mI.inverse(), 1e-12, 1e-10));
  EXPECT_TRUE(ck::relativePose(ck::RigidTransform::identity(), ck::RigidTransform::identity())
                  .isApprox(ck::RigidTransform::identity(), 0.0, 0.0));

  // expressInFrame: a rotation about the frame's z axis through the frame origin becomes Rz about 0.
  const ck::RigidTransform frame = randomRigid(rng);
  const ck::RigidTransform local{ck::rotationFromAngleAxis(Eigen::Vector3d::UnitZ(), 0.4), Eigen::Vector3d::Zero()};
  const ck::RigidTransform world = frame * local * frame.inverse();
  EXPECT_TRUE(ck::expressInFrame(world, frame).isApprox(local, 1e-12, 1e-10));
}

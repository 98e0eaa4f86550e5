#include "carpus/kinematics/helical_axis.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <random>

#include "carpus/surface/error.h"

namespace ck = carpus::kinematics;
using ::testing::HasSubstr;

namespace {

// Least-norm point of the line through q with direction n.
Eigen::Vector3d footOfPerpendicular(const Eigen::Vector3d& q, const Eigen::Vector3d& n) { return q - n.dot(q) * n; }

void expectNoNaN(const ck::HelicalAxis& h) {
  EXPECT_TRUE(std::isfinite(h.angle));
  EXPECT_TRUE(std::isfinite(h.translation));
  EXPECT_TRUE(h.axis.allFinite());
  EXPECT_TRUE(h.point.allFinite());
}

Eigen::Vector3d randomUnit(std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  return Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
}

}  // namespace

TEST(HelicalAxis, PureRotationAboutOffsetAxis) {
  const Eigen::Vector3d n = Eigen::Vector3d(1, 2, 3).normalized();
  const Eigen::Vector3d q(10.0, -5.0, 7.0);
  const double phi = ck::degToRad(40.0);
  const ck::RigidTransform t = ck::screwMotion(n, q, phi, 0.0);
  // The defining property: points of the axis do not move.
  EXPECT_NEAR((t.apply(q + 3.0 * n) - (q + 3.0 * n)).norm(), 0.0, 1e-12);
  const ck::HelicalAxis h = ck::helicalAxis(t);
  EXPECT_TRUE(h.axisDefined);
  EXPECT_NEAR(h.angle, phi, 1e-12);
  EXPECT_NEAR(h.angleDegrees(), 40.0, 1e-10);
  EXPECT_NEAR((h.axis - n).norm(), 0.0, 1e-12);
  EXPECT_NEAR(h.translation, 0.0, 1e-12);
  EXPECT_NEAR((h.point - footOfPerpendicular(q, n)).norm(), 0.0, 1e-9);
  EXPECT_NEAR(h.point.dot(n), 0.0, 1e-12);
  // Point in the plane through a reference (e.g. a bone centroid) perpendicular to the axis.
  const Eigen::Vector3d centroid(30.0, 20.0, -10.0);
  const Eigen::Vector3d qc = ck::axisPointNear(h, centroid);
  EXPECT_NEAR((qc - centroid).dot(n), 0.0, 1e-9);
  EXPECT_NEAR(((qc - q) - (qc - q).dot(n) * n).norm(), 0.0, 1e-9);  // on the axis
}

TEST(HelicalAxis, ScrewWithKnownPitch) {
  const Eigen::Vector3d n = Eigen::Vector3d(-0.2, 0.7, 0.4).normalized();
  const Eigen::Vector3d q(-4.0, 25.0, 13.0);
  const double phi = ck::degToRad(65.0), d = 3.5;  // pitch d / phi mm/rad
  const ck::HelicalAxis h = ck::helicalAxis(ck::screwMotion(n, q, phi, d));
  EXPECT_TRUE(h.axisDefined);
  EXPECT_NEAR(h.angle, phi, 1e-12);
  EXPECT_NEAR((h.axis - n).norm(), 0.0, 1e-12);
  EXPECT_NEAR(h.translation, d, 1e-10);
  EXPECT_NEAR((h.point - footOfPerpendicular(q, n)).norm(), 0.0, 1e-9);
  // Negative rotation about n is a positive rotation about -n; translation sign follows the axis.
  const ck::HelicalAxis hn = ck::helicalAxis(ck::screwMotion(n, q, -phi, d));
  EXPECT_NEAR(hn.angle, phi, 1e-12);
  EXPECT_NEAR((hn.axis + n).norm(), 0.0, 1e-12);
  EXPECT_NEAR(hn.translation, -d, 1e-10);
  EXPECT_NEAR((hn.point - footOfPerpendicular(q, n)).norm(), 0.0, 1e-9);
}

TEST(HelicalAxis, NearAndAt180Degrees) {
  const Eigen::Vector3d n = Eigen::Vector3d(0.3, 0.5, -0.2).normalized();  // largest component positive
  const Eigen::Vector3d q(5.0, -8.0, 2.0);
  const double d = -1.25;
  for (double deg : {179.0, 179.9, 179.99999}) {
    const double phi = ck::degToRad(deg);
    const ck::HelicalAxis h = ck::helicalAxis(ck::screwMotion(n, q, phi, d));
    EXPECT_NEAR(h.angle, phi, 1e-12) << deg;
    EXPECT_NEAR((h.axis - n).norm(), 0.0, 1e-9) << deg;
    EXPECT_NEAR(h.translation, d, 1e-9) << deg;
    EXPECT_NEAR((h.point - footOfPerpendicular(q, n)).norm(), 0.0, 1e-9) << deg;
  }
  // Exactly 180 degrees: R = 2 n n^T - I (symmetric, no skew part).
  const Eigen::Matrix3d r = 2.0 * n * n.transpose() - Eigen::Matrix3d::Identity();
  const ck::RigidTransform t{r, q - r * q + d * n};
  const ck::HelicalAxis h = ck::helicalAxis(t);
  EXPECT_NEAR(h.angle, ck::kPi, 1e-15);
  EXPECT_NEAR((h.axis - n).norm(), 0.0, 1e-12);
  EXPECT_NEAR(h.translation, d, 1e-12);
  EXPECT_NEAR((h.point - footOfPerpendicular(q, n)).norm(), 0.0, 1e-12);
  EXPECT_TRUE(ck::screwMotion(h).isApprox(t, 1e-12, 1e-12));
  // Same motion described with -n: the sign rule (largest axis component positive) returns +n.
  const ck::HelicalAxis h2 = ck::helicalAxis(ck::RigidTransform{r, q - r * q - d * (-n)});
  EXPECT_NEAR((h2.axis - n).norm(), 0.0, 1e-12);
  EXPECT_NEAR(h2.translation, d, 1e-12);
  // An axis whose largest component is negative is reported flipped, translation flipped, same line.
  const Eigen::Vector3d m = Eigen::Vector3d(0.1, -0.9, 0.2).normalized();
  const Eigen::Matrix3d rm = 2.0 * m * m.transpose() - Eigen::Matrix3d::Identity();
  const ck::RigidTransform tm{rm, q - rm * q + 2.0 * m};
  const ck::HelicalAxis hm = ck::helicalAxis(tm);
  EXPECT_NEAR((hm.axis + m).norm(), 0.0, 1e-12);
  EXPECT_NEAR(hm.translation, -2.0, 1e-12);
  EXPECT_NEAR((hm.point - footOfPerpendicular(q, m)).norm(), 0.0, 1e-12);
  EXPECT_TRUE(ck::screwMotion(hm).isApprox(tm, 1e-12, 1e-12));
}

TEST(HelicalAxis, SmallAngleAxisUndefinedByDefault) {
  const Eigen::Vector3d n = Eigen::Vector3d(2, -1, 0.5).normalized();
  const Eigen::Vector3d q(3.0, 4.0, -6.0);
  const double phi = ck::degToRad(0.01), d = 0.8;
  const ck::RigidTransform t = ck::screwMotion(n, q, phi, d);
  const ck::HelicalAxis h = ck::helicalAxis(t);
  expectNoNaN(h);
  EXPECT_FALSE(h.axisDefined);
  EXPECT_NEAR(h.angle, phi, 1e-12);
  EXPECT_NEAR((h.axis - n).norm(), 0.0, 1e-9);
  EXPECT_NEAR(h.translation, d, 1e-9);
  EXPECT_EQ(h.point, Eigen::Vector3d::Zero());
  EXPECT_EQ(ck::axisPointNear(h, Eigen::Vector3d(1, 2, 3)), Eigen::Vector3d::Zero());
  // With a lower threshold the location is reported; its conditioning is |t| eps / phi (~1e-12 * 1e4).
  ck::HelicalAxisOptions opt;
  opt.minAngleDegrees = 0.001;
  const ck::HelicalAxis hl = ck::helicalAxis(t, opt);
  EXPECT_TRUE(hl.axisDefined);
  EXPECT_NEAR((hl.point - footOfPerpendicular(q, n)).norm(), 0.0, 1e-7);
  // The 2-degree default boundary.
  EXPECT_FALSE(ck::helicalAxis(ck::screwMotion(n, q, ck::degToRad(1.999), d)).axisDefined);
  EXPECT_TRUE(ck::helicalAxis(ck::screwMotion(n, q, ck::degToRad(2.001), d)).axisDefined);
}

TEST(HelicalAxis, IdentityAndPureTranslation) {
  const ck::HelicalAxis id = ck::helicalAxis(ck::RigidTransform::identity());
  expectNoNaN(id);
  EXPECT_EQ(id.angle, 0.0);
  EXPECT_EQ(id.translation, 0.0);
  EXPECT_EQ(id.axis, Eigen::Vector3d::Zero());
  EXPECT_EQ(id.point, Eigen::Vector3d::Zero());
  EXPECT_FALSE(id.axisDefined);
  EXPECT_TRUE(ck::screwMotion(id).isApprox(ck::RigidTransform::identity(), 0.0, 0.0));

  const ck::RigidTransform shift{Eigen::Matrix3d::Identity(), Eigen::Vector3d(3, 0, -4)};
  const ck::HelicalAxis h = ck::helicalAxis(shift);
  expectNoNaN(h);
  EXPECT_FALSE(h.axisDefined);
  EXPECT_EQ(h.angle, 0.0);
  EXPECT_NEAR(h.translation, 5.0, 1e-15);
  EXPECT_NEAR((h.axis - Eigen::Vector3d(0.6, 0, -0.8)).norm(), 0.0, 1e-15);
  EXPECT_TRUE(ck::screwMotion(h).isApprox(shift, 0.0, 1e-15));
}

TEST(HelicalAxis, RoundTripAxisTransformAxis) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> ang(ck::degToRad(2.5), ck::kPi - 1e-6);
  std::uniform_real_distribution<double> pos(-40.0, 40.0);
  for (int k = 0; k < 500; ++k) {
    const Eigen::Vector3d n = randomUnit(rng);
    const Eigen::Vector3d q(pos(rng), pos(rng), pos(rng));
    const double phi = ang(rng), d = 0.2 * pos(rng);
    const ck::RigidTransform t = ck::screwMotion(n, q, phi, d);
    const ck::HelicalAxis h = ck::helicalAxis(t);
    ASSERT_TRUE(h.axisDefined);
    EXPECT_NEAR(h.angle, phi, 1e-9);
    EXPECT_NEAR((h.axis - n).norm(), 0.0, 1e-9);
    EXPECT_NEAR(h.translation, d, 1e-9);
    EXPECT_NEAR((h.point - footOfPerpendicular(q, n)).norm(), 0.0, 1e-9);
    // transform -> axis -> transform
    EXPECT_TRUE(ck::screwMotion(h).isApprox(t, 1e-12, 1e-9));
  }
}

TEST(HelicalAxis, OutputsAreFiniteForDegenerateInputs) {
  const Eigen::Vector3d n = Eigen::Vector3d(1, 1, 1).normalized();
  for (double phi : {0.0, 1e-300, 1e-16, 1e-13, 1e-10, 1e-6, ck::kPi, ck::kPi - 1e-15}) {
    for (const Eigen::Vector3d& t : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1e-300, 0, 0), Eigen::Vector3d(5, -3, 2)}) {
      ck::HelicalAxisOptions opt;
      opt.minAngleDegrees = 0.0;
      const ck::HelicalAxis h = ck::helicalAxis(ck::RigidTransform{ck::rotationFromAngleAxis(n, phi), t}, opt);
      expectNoNaN(h);
      EXPECT_GE(h.angle, 0.0);
      EXPECT_LE(h.angle, ck::kPi);
    }
  }
}

TEST(HelicalAxis, RejectsBadInput) {
  ck::RigidTransform t;
  t.translation.x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(ck::helicalAxis(t), carpus::InvalidInput);
  ck::HelicalAxisOptions opt;
  opt.minAngleDegrees = -1.0;
  try {
    ck::helicalAxis(ck::RigidTransform::identity(), opt);
    ADD_FAILURE() << "no exception";
  } catch (const carpus::InvalidInput& e) {
    EXPECT_THAT(e.what(), HasSubstr("minAngleDegrees"));
  }
  EXPECT_THROW(ck::screwMotion(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), 1.0, 0.0), carpus::InvalidInput);
  EXPECT_THROW(ck::screwMotion(Eigen::Vector3d::UnitX(), Eigen::Vector3d(0, std::nan(""), 0), 1.0, 0.0),
               carpus::InvalidInput);
}

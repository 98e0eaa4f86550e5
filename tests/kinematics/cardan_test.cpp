#include "carpus/kinematics/cardan.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <functional>
#include <limits>
#include <random>

#include "carpus/surface/error.h"

namespace ck = carpus::kinematics;
using ::testing::HasSubstr;

namespace {

Eigen::Matrix3d rx(double a) { return ck::elementaryRotation(0, a); }
Eigen::Matrix3d ry(double a) { return ck::elementaryRotation(1, a); }
Eigen::Matrix3d rz(double a) { return ck::elementaryRotation(2, a); }

std::string messageOf(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const carpus::InvalidInput& e) {
    return e.what();
  }
  return "(no exception)";
}

}  // namespace

TEST(Cardan, ElementaryRotationsAreRightHanded) {
  EXPECT_TRUE((rz(ck::kPi / 2) * Eigen::Vector3d::UnitX()).isApprox(Eigen::Vector3d::UnitY(), 1e-15));
  EXPECT_TRUE((rx(ck::kPi / 2) * Eigen::Vector3d::UnitY()).isApprox(Eigen::Vector3d::UnitZ(), 1e-15));
  EXPECT_TRUE((ry(ck::kPi / 2) * Eigen::Vector3d::UnitZ()).isApprox(Eigen::Vector3d::UnitX(), 1e-15));
}

TEST(Cardan, ComposeIsIntrinsicProduct) {
  const double a = 0.3, b = -0.7, c = 1.1;
  EXPECT_TRUE(ck::composeRotation("zxy", Eigen::Vector3d(a, b, c)).isApprox(rz(a) * rx(b) * ry(c), 1e-15));
  EXPECT_TRUE(ck::composeRotation("XYZ", Eigen::Vector3d(a, b, c)).isApprox(rx(a) * ry(b) * rz(c), 1e-15));
  EXPECT_TRUE(ck::composeRotation("zxz", Eigen::Vector3d(a, b, c)).isApprox(rz(a) * rx(b) * rz(c), 1e-15));
  EXPECT_EQ(ck::parseAxisSequence("ZxY").name(), "zxy");
}

TEST(Cardan, AllTwelveSequencesRecoverKnownCompositions) {
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> outer(-ck::kPi + 1e-3, ck::kPi - 1e-3);
  std::uniform_real_distribution<double> midCardan(-ck::kPi / 2 + 1e-3, ck::kPi / 2 - 1e-3);
  std::uniform_real_distribution<double> midEuler(1e-3, ck::kPi - 1e-3);
  for (const std::string& order : ck::allAxisSequences()) {
    const ck::AxisSequence seq = ck::parseAxisSequence(order);
    // A fixed known case per order plus random ones.
    std::vector<Eigen::Vector3d> cases{Eigen::Vector3d(ck::degToRad(30), ck::degToRad(seq.isEuler() ? 50 : -20),
                                                       ck::degToRad(10))};
    for (int k = 0; k < 200; ++k)
      cases.emplace_back(outer(rng), seq.isEuler() ? midEuler(rng) : midCardan(rng), outer(rng));
    for (const Eigen::Vector3d& angles : cases) {
      const Eigen::Matrix3d r = ck::composeRotation(order, angles);
      const ck::CardanAngles ca = ck::decomposeRotation(r, order);
      EXPECT_FALSE(ca.gimbalLock) << order;
      EXPECT_NEAR((ca.angles - angles).cwiseAbs().maxCoeff(), 0.0, 1e-9) << order << " " << angles.transpose();
    }
  }
}

TEST(Cardan, RangesAreCanonical) {
  // An out-of-range middle angle is folded: the decomposition returns the canonical equivalent.
  const Eigen::Matrix3d r = ck::composeRotation("zxy", Eigen::Vector3d(0.2, 2.0, -0.4));  // middle > 90 deg
  const ck::CardanAngles ca = ck::decomposeRotation(r, "zxy");
  EXPECT_LE(std::abs(ca.angles(1)), ck::kPi / 2);
  EXPECT_TRUE(ck::composeRotation("zxy", ca.angles).isApprox(r, 1e-12));
  const Eigen::Matrix3d e = ck::composeRotation("zxz", Eigen::Vector3d(0.2, -1.0, 0.4));  // negative middle
  const ck::CardanAngles ea = ck::decomposeRotation(e, "zxz");
  EXPECT_GE(ea.angles(1), 0.0);
  EXPECT_TRUE(ck::composeRotation("zxz", ea.angles).isApprox(e, 1e-12));
  // Half turn about the first axis comes back as +pi, not -pi.
  EXPECT_EQ(ck::decomposeRotation(Eigen::Vector3d(-1, -1, 1).asDiagonal().toDenseMatrix(), "zxy").angles(0), ck::kPi);
}

TEST(Cardan, GimbalLockIsFlaggedWithDeterministicSplit) {
  for (const std::string& order : ck::allAxisSequences()) {
    const ck::AxisSequence seq = ck::parseAxisSequence(order);
    const std::vector<double> locks =
        seq.isEuler() ? std::vector<double>{0.0, ck::kPi} : std::vector<double>{ck::kPi / 2, -ck::kPi / 2};
    for (double mid : locks) {
      for (double offset : {0.0, 5e-7}) {
        const double m = mid + (mid > 0 ? -offset : offset);
        const Eigen::Matrix3d r = ck::composeRotation(order, Eigen::Vector3d(0.4, m, -0.9));
        const ck::CardanAngles ca = ck::decomposeRotation(r, order);
        EXPECT_TRUE(ca.gimbalLock) << order << " " << m;
        EXPECT_EQ(ca.angles(2), 0.0) << order;
        EXPECT_TRUE(ca.angles.allFinite());
        EXPECT_NEAR(ca.angles(1), m, 1e-9) << order;
        // Recomposition matches to about the lock tolerance (exactly when exactly locked).
        const double err = (ck::composeRotation(order, ca.angles) - r).cwiseAbs().maxCoeff();
        EXPECT_LT(err, offset == 0.0 ? 1e-12 : 2e-6) << order << " " << m;
      }
    }
  }
  // Just outside the tolerance: not flagged, exact.
  const Eigen::Matrix3d r = ck::composeRotation("zxy", Eigen::Vector3d(0.4, ck::kPi / 2 - 1e-4, -0.9));
  const ck::CardanAngles ca = ck::decomposeRotation(r, "zxy");
  EXPECT_FALSE(ca.gimbalLock);
  EXPECT_NEAR((ca.angles - Eigen::Vector3d(0.4, ck::kPi / 2 - 1e-4, -0.9)).cwiseAbs().maxCoeff(), 0.0, 1e-9);
}

TEST(Cardan, RejectsBadSequencesAndNaN) {
  EXPECT_THAT(messageOf([] { ck::parseAxisSequence("xxy"); }), HasSubstr("consecutive axes must differ"));
  EXPECT_THAT(messageOf([] { ck::parseAxisSequence("xay"); }), HasSubstr("'a' is not an axis"));
  EXPECT_THAT(messageOf([] { ck::parseAxisSequence("xy"); }), HasSubstr("axis sequence 'xy'"));
  Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
  r(1, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(messageOf([&] { ck::decomposeRotation(r, "zxy"); }), HasSubstr("non-finite"));
}

TEST(Cardan, WristAnglesIsbConvention) {
  const double flex = ck::degToRad(25), dev = ck::degToRad(-12), ax = ck::degToRad(4);
  const Eigen::Matrix3d joint = rz(flex) * rx(dev) * ry(ax);
  const ck::WristAngles w = ck::wristAngles(joint);
  EXPECT_NEAR(w.flexion, flex, 1e-12);
  EXPECT_NEAR(w.deviation, dev, 1e-12);
  EXPECT_NEAR(w.axialRotation, ax, 1e-12);
  EXPECT_FALSE(w.gimbalLock);
  const ck::WristAngles l = ck::wristAngles(joint, ck::WristSide::Left);
  EXPECT_NEAR(l.flexion, flex, 1e-12);
  EXPECT_NEAR(l.deviation, -dev, 1e-12);
  EXPECT_NEAR(l.axialRotation, -ax, 1e-12);

  // Anatomical meaning with ISB radius axes (X volar, Y proximal, Z radial for a right wrist): positive
  // flexion moves the distal direction (-Y) toward volar (+X); positive deviation moves it toward -Z (ulnar).
  const Eigen::Vector3d distal(0, -1, 0);
  EXPECT_GT((rz(0.2) * distal).x(), 0.0);
  EXPECT_LT((rx(0.2) * distal).z(), 0.0);
}

TEST(Cardan, WristAnglesFromPosesAndFrames) {
  std::mt19937 rng(22);
  std::normal_distribution<double> g(0.0, 1.0);
  auto randomRigid = [&]() {
    return ck::RigidTransform{ck::rotationFromAngleAxis(Eigen::Vector3d(g(rng), g(rng), g(rng)), 2.0 * g(rng)),
                              Eigen::Vector3d(30 * g(rng), 30 * g(rng), 30 * g(rng))};
  };
  const ck::RigidTransform radiusFrame = randomRigid();  // frame -> reference-scan coordinates
  const ck::RigidTransform radiusPose = randomRigid();   // the forearm moved between scans
  const double flex = ck::degToRad(-35), dev = ck::degToRad(15), ax = ck::degToRad(-3);
  // Motion of the capitate relative to the radius, expressed in the radius frame (about an arbitrary
  // centre), mapped to reference-scan coordinates.
  const ck::RigidTransform local{ck::composeRotation("zxy", Eigen::Vector3d(flex, dev, ax)), Eigen::Vector3d(1, 2, 3)};
  const ck::RigidTransform capitatePose = radiusPose * radiusFrame * local * radiusFrame.inverse();
  const ck::WristAngles w = ck::wristAngles(radiusPose, capitatePose, radiusFrame, radiusFrame);
  EXPECT_NEAR(w.flexion, flex, 1e-10);
  EXPECT_NEAR(w.deviation, dev, 1e-10);
  EXPECT_NEAR(w.axialRotation, ax, 1e-10);
  // Reference position: all zero.
  const ck::WristAngles zero = ck::wristAngles(ck::RigidTransform::identity(), ck::RigidTransform::identity(),
                                               radiusFrame, radiusFrame);
  EXPECT_NEAR(std::abs(zero.flexion) + std::abs(zero.deviation) + std::abs(zero.axialRotation), 0.0, 1e-12);
  // Separate distal frame: the joint rotation is the distal frame in the radius frame.
  const ck::RigidTransform capFrame = randomRigid();
  const Eigen::Matrix3d jr = ck::jointRotation(radiusPose, capitatePose, radiusFrame, capFrame);
  EXPECT_TRUE(jr.isApprox(local.rotation * radiusFrame.rotation.transpose() * capFrame.rotation, 1e-12));
}

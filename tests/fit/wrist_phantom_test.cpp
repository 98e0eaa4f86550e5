#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <set>

#include "carpus/fit/wrist_phantom.h"

using namespace carpus;
using namespace carpus::fit;

namespace {

std::string messageOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InvalidInput& e) {
    return e.what();
  }
  return "<no InvalidInput thrown>";
}

const WristPhantom& phantom() {
  static const WristPhantom w = makeWristPhantom();
  return w;
}

std::vector<std::pair<int, int>> allPairs(int n) {
  std::vector<std::pair<int, int>> p;
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) p.emplace_back(i, j);
  return p;
}

bool isArticulation(const WristPhantom& w, int a, int b) {
  for (const auto& [i, j] : w.articulations)
    if ((i == a && j == b) || (i == b && j == a)) return true;
  return false;
}

}  // namespace

TEST(WristPhantom, FifteenNamedBonesAndTenPositions) {
  const auto t0 = std::chrono::steady_clock::now();
  const WristPhantom w = makeWristPhantom();
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(ms, 1000.0);
  ASSERT_EQ(w.nBones(), 15);
  EXPECT_EQ(wristBoneNames().size(), 15u);
  std::set<std::string> names;
  for (int b = 0; b < w.nBones(); ++b) {
    names.insert(w.bones[b].name);
    EXPECT_EQ(w.bones[b].name, wristBoneNames()[b]);
    EXPECT_EQ(w.boneIndex(w.bones[b].name), b);
  }
  EXPECT_EQ(names.size(), 15u);
  EXPECT_EQ(messageOf([&] { w.boneIndex("sesamoid"); }),
            "unknown wrist bone 'sesamoid'; bones: radius, ulna, scaphoid, lunate, triquetrum, pisiform, trapezium, "
            "trapezoid, capitate, hamate, mc1, mc2, mc3, mc4, mc5");
  ASSERT_EQ(w.nPositions(), 10);
  EXPECT_EQ(w.positions[0].name, "neutral");
  EXPECT_EQ(w.positionIndex("ext40"), 4);
  EXPECT_NE(messageOf([&] { w.positionIndex("fist"); }).find("unknown wrist position 'fist'; positions: neutral"),
            std::string::npos);
  EXPECT_GE(w.articulations.size(), 20u);
  for (const auto& [a, b] : w.articulations) EXPECT_LT(a, b);
  WristPhantomOptions o;
  o.positions = 3;
  EXPECT_EQ(makeWristPhantom(o).nPositions(), 3);
  o.positions = 11;
  EXPECT_EQ(messageOf([&] { makeWristPhantom(o); }), "WristPhantomOptions.positions is 11; expected 1..10");
}

TEST(WristPhantom, MotionsAreRigidNeutralIsIdentityHandMovesTogether) {
  const WristPhantom& w = phantom();
  for (int p = 0; p < w.nPositions(); ++p) {
    ASSERT_EQ(static_cast<int>(w.positions[p].motion.size()), w.nBones());
    for (int b = 0; b < w.nBones(); ++b) {
      const Eigen::Matrix3d R = w.positions[p].motion[b].linear();
      EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 1e-12);
      EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
      if (p == 0) EXPECT_TRUE(w.positions[p].motion[b].isApprox(Eigen::Isometry3d::Identity(), 0));
    }
    // Radius and ulna fixed; distal row and metacarpals share the hand's motion.
    EXPECT_TRUE(w.positions[p].motion[w.boneIndex("radius")].isApprox(Eigen::Isometry3d::Identity(), 0));
    EXPECT_TRUE(w.positions[p].motion[w.boneIndex("ulna")].isApprox(Eigen::Isometry3d::Identity(), 0));
    const Eigen::Isometry3d hand = w.positions[p].motion[w.boneIndex("capitate")];
    for (const char* n : {"trapezium", "trapezoid", "hamate", "mc1", "mc2", "mc3", "mc4", "mc5"})
      EXPECT_LT((w.positions[p].motion[w.boneIndex(n)].matrix() - hand.matrix()).norm(), 1e-15) << n;
    // Hand angle: the capitate's long axis turns by the hand angles; the lunate by about half.
    const double handAngle = Eigen::AngleAxisd(hand.linear()).angle();
    const double expected =
        std::hypot(w.positions[p].flexionDeg, w.positions[p].radialDeviationDeg) * 3.14159265358979323846 / 180;
    EXPECT_NEAR(handAngle, expected, 1e-12) << w.positions[p].name;
    const double lunateAngle = Eigen::AngleAxisd(w.positions[p].motion[w.boneIndex("lunate")].linear()).angle();
    if (p > 0) {
      EXPECT_GT(lunateAngle, 0.3 * handAngle);
      EXPECT_LT(lunateAngle, 0.7 * handAngle);
    }
  }
  // Smooth in the angles: a small change of the angles moves every bone a little.
  const WristPosition a = makeWristPosition(w, "a", 20, 5), b = makeWristPosition(w, "b", 20.001, 5);
  for (int k = 0; k < w.nBones(); ++k) EXPECT_LT((a.motion[k].matrix() - b.motion[k].matrix()).norm(), 1e-4);
}

TEST(WristPhantom, SizesArePlausible) {
  const WristPhantom& w = phantom();
  for (int b = 0; b < w.nBones(); ++b) {
    const WristBone& bone = w.bones[b];
    const Eigen::Vector3d size = bone.shape.boundingBox().sizes();
    if (!bone.shape.isOpen()) {
      EXPECT_GT(size.maxCoeff(), 9.0) << bone.name;   // box includes a ~1-2 mm margin
      EXPECT_LT(size.maxCoeff(), 30.0) << bone.name;
    }
  }
  // The carpus is 35-50 mm wide (radial edge of the scaphoid to the ulnar edge of the triquetrum).
  const PolygonMesh s = wristTruthMesh(w, w.boneIndex("scaphoid"), 0, 1.0);
  const PolygonMesh t = wristTruthMesh(w, w.boneIndex("triquetrum"), 0, 1.0);
  const double width = s.vertices.col(0).maxCoeff() - t.vertices.col(0).minCoeff();
  EXPECT_GT(width, 35.0);
  EXPECT_LT(width, 50.0);
  // Proximal row proximal of the distal row (centres of the truth meshes along z).
  const double zLunate = wristTruthMesh(w, w.boneIndex("lunate"), 0, 1.0).vertices.col(2).mean();
  const double zCapitate = wristTruthMesh(w, w.boneIndex("capitate"), 0, 1.0).vertices.col(2).mean();
  const double zMc3 = wristTruthMesh(w, w.boneIndex("mc3"), 0, 1.0).vertices.col(2).mean();
  EXPECT_LT(zLunate, zCapitate);
  EXPECT_LT(zCapitate, zMc3);
}

TEST(WristPhantom, JointSpacesInRangeAndNoInterpenetrationInAnyPosition) {
  const WristPhantom& w = phantom();
  const auto pairs = allPairs(w.nBones());
  const Eigen::MatrixXd g = measureWristGaps(w, pairs, 1.0);
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const auto [a, b] = pairs[i];
    const bool art = isArticulation(w, a, b);
    const std::string label = w.bones[a].name + "-" + w.bones[b].name;
    if (art) EXPECT_TRUE(std::isfinite(g(i, 0))) << label;
    if (art) {
      EXPECT_GE(g(i, 0), 0.8) << label << " at neutral";
      EXPECT_LE(g(i, 0), 3.0) << label << " at neutral";
    }
    for (int p = 0; p < w.nPositions(); ++p) {
      if (art) EXPECT_GE(g(i, p), 0.3) << label << " in " << w.positions[p].name;
      else EXPECT_GT(g(i, p), 0.1) << label << " in " << w.positions[p].name;
    }
  }
}

TEST(WristPhantom, GapMeasureAgreesWithBruteForce) {
  // The gap of one pair against the minimum over a fine truth mesh of the signed distances.
  const WristPhantom& w = phantom();
  const int a = w.boneIndex("lunate"), b = w.boneIndex("capitate"), p = w.positionIndex("flex40");
  const double g = measureWristGaps(w, {{a, b}}, 1.0)(0, p);
  const PolygonMesh M = truthMesh(w.bones[a].shape, 0.3);
  const Eigen::Isometry3d T = w.pose(b, p).inverse() * w.pose(a, p);
  double bf = 1e300;
  for (Eigen::Index v = 0; v < M.vertices.rows(); ++v) {
    const Eigen::Vector3d x = T * Eigen::Vector3d(M.vertices.row(v).transpose());
    if (w.bones[b].shape.value(x) < 3.0) bf = std::min(bf, w.bones[b].shape.signedDistanceToTruth(x));
  }
  EXPECT_LE(g, bf + 1e-9);
  EXPECT_GT(g, bf - 0.02);
}

TEST(WristPhantom, SampledBonesLieOnTheMovedTruthOnWorldZSlices) {
  const WristPhantom& w = phantom();
  CtOptions o;
  o.sliceOffset = 0.25;
  o.contourSpacing = 0.5;
  for (const char* name : {"scaphoid", "lunate", "radius", "mc3", "hamate"}) {
    const int b = w.boneIndex(name);
    for (int p : {0, 9}) {
      const CtSampling ct = sampleWristBone(w, b, p, o);
      ASSERT_GT(ct.nSurfacePoints, 200) << name;
      EXPECT_LT((ct.sliceNormal - Eigen::Vector3d::UnitZ()).norm(), 1e-12);
      const Eigen::Isometry3d Tinv = w.pose(b, p).inverse();
      double worst = 0, worstPlane = 0;
      for (Eigen::Index i = 0; i < ct.points.rows(); ++i) {
        const Eigen::Vector3d y = ct.cleanPoints.row(i).transpose();
        worstPlane = std::max(worstPlane, std::abs(y.z() - ct.slicePositions[ct.sliceIndex(i)]));
        const double k = (y.z() - 0.25) / o.sliceSpacing;
        EXPECT_NEAR(k, std::round(k), 1e-9);
        if (i % 7 == 0) worst = std::max(worst, std::abs(w.bones[b].shape.signedDistanceToTruth(Tinv * y)));
      }
      EXPECT_LT(worst, 1e-9) << name << " position " << p;
      EXPECT_LT(worstPlane, 1e-9) << name;
    }
  }
  // An unset offset is the same for every bone of a scan.
  CtOptions u;
  u.contourSpacing = 0.5;
  const CtSampling s1 = sampleWristBone(w, 2, 3, u), s2 = sampleWristBone(w, 8, 3, u);
  const double f1 = s1.slicePositions[0] - std::floor(s1.slicePositions[0]);
  const double f2 = s2.slicePositions[0] - std::floor(s2.slicePositions[0]);
  EXPECT_NEAR(f1, f2, 1e-9);
  CtOptions bad;
  bad.translation = Eigen::Vector3d(1, 0, 0);
  EXPECT_NE(messageOf([&] { sampleWristBone(w, 0, 0, bad); }).find("must be the identity"), std::string::npos);
  EXPECT_NE(messageOf([&] { sampleWristBone(w, 15, 0, {}); }).find("wrist bone index 15 is out of range"),
            std::string::npos);
}

TEST(WristPhantom, TruthMeshIsTheMovedShapeMesh) {
  const WristPhantom& w = phantom();
  const int b = w.boneIndex("triquetrum"), p = w.positionIndex("ud25");
  const PolygonMesh m = wristTruthMesh(w, b, p, 1.0);
  const Eigen::Isometry3d Tinv = w.pose(b, p).inverse();
  for (Eigen::Index v = 0; v < m.vertices.rows(); v += 13)
    EXPECT_LT(std::abs(w.bones[b].shape.value(Tinv * Eigen::Vector3d(m.vertices.row(v).transpose()))), 1e-12);
}

// Prints the joint spaces per articulation (docs/phantom.md): neutral and minimum over positions.
TEST(WristPhantom, PrintJointSpaces) {
  const WristPhantom& w = phantom();
  for (int b = 0; b < w.nBones(); ++b) {
    const PolygonMesh m = wristTruthMesh(w, b, 0, 1.0);
    std::printf("%-11s x [%6.1f %6.1f] y [%6.1f %6.1f] z [%6.1f %6.1f]\n", w.bones[b].name.c_str(),
                m.vertices.col(0).minCoeff(), m.vertices.col(0).maxCoeff(), m.vertices.col(1).minCoeff(),
                m.vertices.col(1).maxCoeff(), m.vertices.col(2).minCoeff(), m.vertices.col(2).maxCoeff());
  }
  const Eigen::MatrixXd g = measureWristGaps(w, w.articulations, 1.0);
  std::printf("| articulation | neutral (mm) | min over positions (mm) | at |\n|---|---|---|---|\n");
  for (std::size_t i = 0; i < w.articulations.size(); ++i) {
    Eigen::Index p;
    const double m = g.row(static_cast<Eigen::Index>(i)).minCoeff(&p);
    std::printf("| %s-%s | %.2f | %.2f | %s |\n", w.bones[w.articulations[i].first].name.c_str(),
                w.bones[w.articulations[i].second].name.c_str(), g(i, 0), m, w.positions[p].name.c_str());
  }
  // The closest pair that does not articulate.
  const auto pairs = allPairs(w.nBones());
  const Eigen::MatrixXd all = measureWristGaps(w, pairs, 1.0);
  double worst = 1e300;
  std::string which;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if (isArticulation(w, pairs[i].first, pairs[i].second)) continue;
    Eigen::Index p;
    const double m = all.row(static_cast<Eigen::Index>(i)).minCoeff(&p);
    if (m < worst) {
      worst = m;
      which = w.bones[pairs[i].first].name + "-" + w.bones[pairs[i].second].name + " in " + w.positions[p].name;
    }
  }
  std::printf("closest non-articulating pair: %s, %.2f mm\n", which.c_str(), worst);
}

// Offline tuning of the bone translations (see the comment on the placement table in
// fit/src/wrist_phantom.cpp). Run with --gtest_also_run_disabled_tests --gtest_filter=*Tune*.
TEST(WristPhantom, DISABLED_TunePlacements) {
  WristPhantom w = makeWristPhantom();
  const int nb = w.nBones(), np = w.nPositions();
  const auto pairs = allPairs(nb);
  std::vector<int> free;
  for (int b = 0; b < nb; ++b)
    if (w.bones[b].name != "radius" && w.bones[b].name != "capitate") free.push_back(b);
  std::vector<Eigen::Vector3d> t0;
  for (const auto& b : w.bones) t0.push_back(b.placement.translation());
  // Residuals of the pairs with bone b (or all pairs for b = -1), from gaps g of those pairs.
  auto pairsOf = [&](int b) {
    std::vector<int> idx;
    for (std::size_t i = 0; i < pairs.size(); ++i)
      if (b < 0 || pairs[i].first == b || pairs[i].second == b) idx.push_back(static_cast<int>(i));
    return idx;
  };
  auto residualsOf = [&](const std::vector<int>& idx, const Eigen::MatrixXd& g) {
    Eigen::VectorXd r(static_cast<Eigen::Index>(idx.size()) * (np + 1));
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const auto [a, b] = pairs[idx[k]];
      const bool art = isArticulation(w, a, b);
      for (int p = 0; p < np; ++p) {
        const double v = std::isfinite(g(k, p)) ? g(k, p) : 10.0;
        const double floor = art ? 0.7 : 1.0;
        r(static_cast<Eigen::Index>(k) * (np + 1) + p) = v < floor ? 3.0 * (v - floor) : 0.0;
      }
      const double v0 = std::isfinite(g(k, 0)) ? g(k, 0) : 10.0;
      r(static_cast<Eigen::Index>(k) * (np + 1) + np) = art ? v0 - 1.5 : 0.0;
    }
    return r;
  };
  auto measure = [&](const std::vector<int>& idx) {
    std::vector<std::pair<int, int>> sub;
    for (int i : idx) sub.push_back(pairs[i]);
    return measureWristGaps(w, sub, 1.0);
  };
  const std::vector<int> every = pairsOf(-1);
  const Eigen::Index nr = static_cast<Eigen::Index>(every.size()) * (np + 1);
  const Eigen::Index nf = 3 * static_cast<Eigen::Index>(free.size());
  for (int it = 0; it < 10; ++it) {
    const Eigen::VectorXd r = residualsOf(every, measure(every));
    std::printf("iteration %d: cost %.4f\n", it, r.squaredNorm());
    std::fflush(stdout);
    Eigen::MatrixXd J = Eigen::MatrixXd::Zero(nr + nf, nf);
    for (std::size_t f = 0; f < free.size(); ++f) {
      const std::vector<int> idx = pairsOf(free[f]);
      Eigen::VectorXd r0(static_cast<Eigen::Index>(idx.size()) * (np + 1));
      for (std::size_t k = 0; k < idx.size(); ++k)
        r0.segment(static_cast<Eigen::Index>(k) * (np + 1), np + 1) = r.segment(static_cast<Eigen::Index>(idx[k]) * (np + 1), np + 1);
      for (int c = 0; c < 3; ++c) {
        const double h = 0.1;
        w.bones[free[f]].placement.translation()(c) += h;
        const Eigen::VectorXd d = (residualsOf(idx, measure(idx)) - r0) / h;
        w.bones[free[f]].placement.translation()(c) -= h;
        const Eigen::Index col = 3 * static_cast<Eigen::Index>(f) + c;
        for (std::size_t k = 0; k < idx.size(); ++k)
          J.block(static_cast<Eigen::Index>(idx[k]) * (np + 1), col, np + 1, 1) =
              d.segment(static_cast<Eigen::Index>(k) * (np + 1), np + 1);
        J(nr + col, col) = 0.05;
      }
    }
    Eigen::VectorXd rr(nr + nf);
    rr.head(nr) = r;
    for (std::size_t f = 0; f < free.size(); ++f)
      rr.segment<3>(nr + 3 * static_cast<Eigen::Index>(f)) = 0.05 * (w.bones[free[f]].placement.translation() - t0[free[f]]);
    const Eigen::MatrixXd A = J.transpose() * J + 0.05 * Eigen::MatrixXd::Identity(nf, nf);
    Eigen::VectorXd step = -A.ldlt().solve(J.transpose() * rr);
    const double len = step.cwiseAbs().maxCoeff();
    if (len > 1.5) step *= 1.5 / len;
    for (std::size_t f = 0; f < free.size(); ++f)
      w.bones[free[f]].placement.translation() += step.segment<3>(3 * static_cast<Eigen::Index>(f));
  }
  for (const auto& b : w.bones) {
    const Eigen::Vector3d t = b.placement.translation();
    std::printf("%-11s {%.2f, %.2f, %.2f}\n", b.name.c_str(), t.x(), t.y(), t.z());
  }
  const Eigen::MatrixXd g = measureWristGaps(w, pairs, 1.0);
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const double m = g.row(static_cast<Eigen::Index>(i)).minCoeff();
    if (isArticulation(w, pairs[i].first, pairs[i].second) || m < 1.0)
      std::printf("%s-%s%s neutral %.2f min %.2f\n", w.bones[pairs[i].first].name.c_str(),
                  w.bones[pairs[i].second].name.c_str(),
                  isArticulation(w, pairs[i].first, pairs[i].second) ? "" : " (non-art.)", g(i, 0), m);
  }
}

TEST(WristPhantom, VariedInstancesDifferFromTheNominalOne) {
  WristPhantomOptions o;
  o.seed = 5;
  o.positions = 3;
  const WristPhantom v = makeWristPhantom(o);
  ASSERT_EQ(v.nBones(), 15);
  const Eigen::Vector3d x(0.5, 0.5, 0.5);
  EXPECT_NE(v.bones[3].shape.value(x), phantom().bones[3].shape.value(x));
  EXPECT_TRUE(v.bones[3].placement.isApprox(phantom().bones[3].placement, 0));
  // Informational: the varied joint spaces (guarantees hold for the nominal shapes only).
  const Eigen::MatrixXd g = measureWristGaps(v, v.articulations, 1.0);
  std::printf("seed 5, amount %.2f: smallest articulation gap %.2f mm\n", o.variationAmount, g.minCoeff());
  o.variationAmount = 0.5;
  EXPECT_EQ(messageOf([&] { makeWristPhantom(o); }),
            "WristPhantomOptions.variationAmount is 0.5; expected a value in [0, 0.1]");
}

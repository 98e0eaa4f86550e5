// Warm starts of the joint-space analysis (issue #6): on fitted phantom wrist bones in several
// positions, the warm-started batch (queries seeded along A's sample graph, Lipschitz skips, seeded
// contact-field and closest-pair queries) gives the answers of the cold reference path to 1e-9 mm
// (or a closer foot where the cold search missed the global one), and bit for bit the same answers
// with 1 and 2 threads.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <optional>

#include "carpus/analysis/batch.h"
#include "carpus/fit/fit.h"
#include "carpus/fit/wrist_phantom.h"
#include "carpus/surface/polyhedron.h"

namespace ca = carpus::analysis;

namespace {

carpus::kinematics::RigidTransform fromIsometry(const Eigen::Isometry3d& T) {
  carpus::kinematics::RigidTransform r;
  r.rotation = T.linear();
  r.translation = T.translation();
  return r;
}

// Scaphoid, lunate, capitate, hamate, triquetrum fitted to their neutral scans; the phantom's
// articulations among them; positions neutral, flex40, ext40, ud25.
const ca::Scene& wristSample() {
  static std::optional<ca::Scene> scene;
  if (scene) return *scene;
  const carpus::fit::WristPhantom w = carpus::fit::makeWristPhantom();
  const std::vector<std::string> names = {"scaphoid", "lunate", "capitate", "hamate", "triquetrum"};
  std::vector<int> ids;
  ca::Scene s;
  for (const std::string& n : names) {
    const int b = w.boneIndex(n);
    ids.push_back(b);
    carpus::fit::CtOptions o;
    o.contourSpacing = 0.5;
    o.noiseSigma = 0.02;
    const auto scan = carpus::fit::sampleWristBone(w, b, 0, o);
    const auto f = carpus::fit::fitSurface(
        scan.points, carpus::Polyhedron::fromMesh(carpus::fit::phantomGenerator(w.bones[b].shape), "g"), {});
    s.bones.push_back(ca::Bone::fromSurface(n, f.surface));
  }
  for (const std::string& pn : {"neutral", "flex40", "ext40", "ud25"}) {
    const int p = w.positionIndex(pn);
    s.positions.push_back(pn);
    std::vector<carpus::kinematics::RigidTransform> poses;
    for (int b : ids) poses.push_back(fromIsometry(w.positions[p].motion[b]));
    s.poses.push_back(poses);
  }
  for (const auto& [a, b] : w.articulations) {
    int ia = -1, ib = -1;
    for (int k = 0; k < static_cast<int>(ids.size()); ++k) {
      if (ids[k] == a) ia = k;
      if (ids[k] == b) ib = k;
    }
    if (ia >= 0 && ib >= 0) s.pairs.emplace_back(ia, ib);
  }
  s.thresholds = {1.0, 2.0};
  s.targetArea = 10.0;
  scene = std::move(s);
  return *scene;
}

}  // namespace

TEST(JointSpaceWarm, WarmStartsGiveTheColdAnswersOnAWristSample) {
  const ca::Scene& s = wristSample();
  ASSERT_GE(s.pairs.size(), 3u);
  ca::AnalysisOptions cold;
  cold.warmStarts = false;
  cold.threads = 1;
  ca::AnalysisOptions warm1, warm2;
  warm1.threads = 1;
  warm2.threads = 2;
  const ca::SceneAnalysis c = ca::analyzeScene(s, cold);
  const ca::SceneAnalysis w1 = ca::analyzeScene(s, warm1);
  const ca::SceneAnalysis w2 = ca::analyzeScene(s, warm2);
  std::cout << "wrist sample: " << c.pairs.size() << " pairs x " << s.positions.size() << " positions, "
            << c.samples << " samples, " << c.nearSamples << " within the cut-off; cold " << c.seconds
            << " s, warm " << w1.seconds << " s (1 thread)\n";
  EXPECT_GT(c.nearSamples, 10000);
  EXPECT_EQ(c.nearSamples, w1.nearSamples);
  ASSERT_EQ(c.results.size(), w1.results.size());
  // The cold search refines one region per cluster of candidates within two tessellation cells; on
  // these fitted bones it misses the global foot at a few samples where the distance is nearly flat
  // over such a cluster (measured: 12 of 46k, by up to 0.018 mm; docs/closest_point.md). A warm query refines the seed's
  // region on top of the cold candidates, so it is never farther than the cold answer and is closer
  // exactly there. Everywhere else both agree to 1e-9 mm.
  double maxDistance = 0, maxClosest = 0, maxArea = 0, maxPair = 0, maxThreshold = 0, maxGain = 0;
  long long finite = 0, closer = 0;
  for (std::size_t k = 0; k < c.results.size(); ++k) {
    const ca::PairResult &rc = c.results[k], &rw = w1.results[k], &r2 = w2.results[k];
    const ca::DistanceMap mc = ca::expandMap(s, rc), mw = ca::expandMap(s, rw), m2 = ca::expandMap(s, r2);
    ASSERT_EQ(mc.distance.size(), mw.distance.size());
    for (Eigen::Index i = 0; i < mc.distance.size(); ++i) {
      ASSERT_EQ(std::isfinite(mc.distance[i]), std::isfinite(mw.distance[i]))
          << "result " << k << " sample " << i << ": cold " << mc.distance[i] << ", warm " << mw.distance[i];
      ASSERT_EQ(mc.nearest[i], mw.nearest[i]);
      if (std::isfinite(mc.distance[i])) {
        ++finite;
        const double diff = mw.distance[i] - mc.distance[i];
        ASSERT_LT(diff, 1e-9) << "warm farther than cold: result " << k << " sample " << i;
        if (diff < -1e-9) {
          ++closer;
          maxGain = std::max(maxGain, -diff);
        } else {
          maxDistance = std::max(maxDistance, std::abs(diff));
          maxClosest = std::max(maxClosest, (mc.closest.row(i) - mw.closest.row(i)).norm());
        }
      }
      // Thread independence: bit for bit.
      ASSERT_EQ(mw.distance[i], m2.distance[i]);
      ASSERT_EQ(mw.closest.row(i), m2.closest.row(i));
    }
    ASSERT_EQ(rc.contacts.size(), rw.contacts.size());
    for (std::size_t t = 0; t < rc.contacts.size(); ++t) {
      maxArea = std::max(maxArea, std::abs(rc.contacts[t].area - rw.contacts[t].area));
      EXPECT_EQ(rw.contacts[t].area, r2.contacts[t].area);
    }
    EXPECT_EQ(rc.minimum.interpenetrating, rw.minimum.interpenetrating);
    if (std::isfinite(rc.minimum.distance))
      maxPair = std::max(maxPair, std::abs(rc.minimum.distance - rw.minimum.distance));
    EXPECT_EQ(rw.minimum.distance, r2.minimum.distance);
    ASSERT_EQ(rc.targetThreshold.has_value(), rw.targetThreshold.has_value());
    if (rc.targetThreshold) maxThreshold = std::max(maxThreshold, std::abs(*rc.targetThreshold - *rw.targetThreshold));
    EXPECT_EQ(rw.targetThreshold, r2.targetThreshold);
  }
  std::cout << "warm vs cold on " << finite << " samples within the cut-off: equal to " << maxDistance
            << " mm (closest points " << maxClosest << " mm) except " << closer
            << " where the warm foot is closer, by up to " << maxGain << " mm; contact area " << maxArea
            << " mm^2, closest pair " << maxPair << " mm, target threshold " << maxThreshold << " mm\n";
  EXPECT_LT(maxDistance, 1e-9);
  // The foot is less well determined than the distance where the distance is nearly flat along B: a
  // distance known to dd moves the foot by about sqrt(dd * R) over a sheet of curvature radius R
  // (measured 9.3e-7 mm for a distance difference of 2e-14 mm; 5.6e-9 mm on earlier fits of the same bones).
  EXPECT_LT(maxClosest, 1e-5);
  EXPECT_LT(static_cast<double>(closer), 0.005 * static_cast<double>(finite));
  EXPECT_LT(maxGain, 0.05);
  EXPECT_LT(maxArea, 1e-3);
  EXPECT_LT(maxPair, 1e-9);
  // The area solve's tolerance is 1e-6 mm; the samples where the cold query misses the nearest sheet
  // (issue 3, `closer` above) change the area function slightly where they sit near the target's
  // iso-line: measured 1.0e-5 mm on this sample.
  EXPECT_LT(maxThreshold, 5e-5);
}

TEST(JointSpaceWarm, SeededQueriesEqualColdQueriesForAnySeed) {
  // Bone::closestPointSeeded from deliberately bad seeds (a far quad) still gives the global answer.
  const ca::Scene& s = wristSample();
  const ca::Bone& a = s.bones[0];
  const ca::Bone& b = s.bones[1];
  const auto& sites = b.sampleSites();
  double worst = 0;
  int compared = 0;
  for (Eigen::Index i = 0; i < a.samples().rows(); i += 7) {
    const Eigen::Vector3d x = s.poses[0][1].inverse().apply(s.poses[0][0].apply(a.samples().row(i).transpose()));
    const auto cold = b.closestPoint(x, 5.0);
    ca::BoneFoot seed;
    seed.site = sites[static_cast<std::size_t>((i * 131) % static_cast<Eigen::Index>(sites.size()))];
    ca::BoneFoot exact;
    const auto warm = b.closestPointSeeded(x, 5.0, seed, &exact);
    ASSERT_EQ(cold.has_value(), warm.has_value()) << "sample " << i;
    if (!cold) continue;
    ++compared;
    worst = std::max(worst, std::abs(cold->signedDistance - warm->signedDistance));
    worst = std::max(worst, (cold->position - warm->position).norm());
    EXPECT_EQ(exact.distance, warm->distance);
  }
  std::cout << compared << " seeded queries from far seeds: max difference " << worst << " mm\n";
  EXPECT_GT(compared, 100);
  EXPECT_LT(worst, 1e-9);
}

TEST(JointSpaceWarm, UnseededQueriesHandTheirModelOn) {
  // Bone::closestPointSeeded without a seed (foot quad -1): the cold answer, its exact distance also
  // beyond the cut-off, and the answer's model, which seeds the next sample's query to the same answer.
  const ca::Scene& s = wristSample();
  const ca::Bone& a = s.bones[0];
  const ca::Bone& b = s.bones[1];
  int within = 0, beyond = 0, chained = 0, equal = 0;
  for (Eigen::Index i = 0; i + 1 < a.samples().rows(); i += 11) {
    const Eigen::Vector3d x = s.poses[0][1].inverse().apply(s.poses[0][0].apply(a.samples().row(i).transpose()));
    const Eigen::Vector3d y = s.poses[0][1].inverse().apply(s.poses[0][0].apply(a.samples().row(i + 1).transpose()));
    const auto cold = b.closestPoint(x, 5.0);
    ca::BoneFoot exact;
    carpus::FootModel model;
    model.chart = -7;  // a marker no query writes
    const auto f = b.closestPointSeeded(x, 5.0, carpus::FootModel{}, &exact, &model);
    ASSERT_EQ(cold.has_value(), f.has_value()) << "sample " << i;
    if (!std::isfinite(exact.distance)) {  // rejected by a bound: the model untouched
      EXPECT_EQ(model.chart, -7) << "sample " << i;
      continue;
    }
    EXPECT_NEAR(exact.distance, b.closestPoint(x)->distance, 1e-12) << "sample " << i;
    EXPECT_EQ(model.foot.quad, exact.site.quad) << "sample " << i;
    EXPECT_TRUE(model.hasModel()) << "sample " << i;
    if (!cold) {
      ++beyond;
      continue;
    }
    ++within;
    EXPECT_EQ(cold->distance, f->distance) << "sample " << i;
    ca::BoneFoot next;
    const auto g = b.closestPointSeeded(y, 5.0, model, &next, &model);
    const auto gc = b.closestPoint(y, 5.0);
    ASSERT_EQ(g.has_value(), gc.has_value()) << "sample " << i + 1;
    if (g) {
      ++chained;
      // Never farther than the cold search; closer only where its clustering misses (rare, far points).
      EXPECT_LE(g->distance, gc->distance + 1e-12) << "sample " << i + 1;
      equal += std::abs(g->distance - gc->distance) < 1e-9;
    }
  }
  std::cout << within << " within the cut-off, " << beyond << " beyond it with an exact distance, " << chained
            << " chained, " << equal << " of them equal to the cold answer\n";
  EXPECT_GT(within, 20);
  EXPECT_GT(chained, 20);
  EXPECT_GE(equal, chained - 1);
}

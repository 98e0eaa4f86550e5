#include "carpus/analysis/batch.h"

#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>

#include "carpus/surface/error.h"
#include "map_start.h"

namespace carpus::analysis {

namespace {

template <class F>
void parallelTasks(int n, int threads, F&& body) {
  auto run = [&] { tbb::parallel_for(0, n, [&](int i) { body(i); }); };
  if (threads == 1) {
    for (int i = 0; i < n; ++i) body(i);
  } else if (threads <= 0) {
    run();
  } else {
    tbb::task_arena arena(threads);
    arena.execute(run);
  }
}

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

std::vector<std::pair<int, int>> findPairs(const Scene& scene, double distance, int threads) {
  const int nb = static_cast<int>(scene.bones.size()), np = static_cast<int>(scene.positions.size());
  std::vector<std::pair<int, int>> all;
  for (int a = 0; a < nb; ++a)
    for (int b = a + 1; b < nb; ++b) all.emplace_back(a, b);
  std::vector<char> close(all.size(), 0);
  parallelTasks(static_cast<int>(all.size()), threads, [&](int k) {
    const auto [a, b] = all[k];
    DistanceMapOptions o;
    o.maxDistance = distance;
    o.threads = 1;
    for (int p = 0; p < np && !close[k]; ++p) {
      const DistanceMap m = distanceMap({&scene.bones[a], scene.poses[p][a]}, {{&scene.bones[b], scene.poses[p][b]}}, o);
      close[k] = (m.nearest.array() >= 0).any();
    }
  });
  std::vector<std::pair<int, int>> out;
  for (std::size_t k = 0; k < all.size(); ++k)
    if (close[k]) out.push_back(all[k]);
  return out;
}

KeptMap KeptMap::of(const DistanceMap& map) {
  if (map.nearest.size() != map.distance.size() || map.closest.rows() != map.distance.size())
    CARPUS_THROW_INPUT("kept distance map: ", map.distance.size(), " distances but ", map.nearest.size(),
                       " nearest indices and ", map.closest.rows(), " closest points");
  if ((map.nearest.array() > 0).any())
    CARPUS_THROW_INPUT("kept distance map: the map is against more than one bone (a nearest index > 0)");
  KeptMap k;
  k.distance = map.distance;
  k.normalDistance = map.normalDistance;
  k.penetrating = map.penetrating;
  k.maxDistance = map.maxDistance;
  const Eigen::Index n = map.distance.size();
  k.nearSamples.reserve(static_cast<std::size_t>(map.distance.array().isFinite().count()));
  for (Eigen::Index i = 0; i < n; ++i)
    if (std::isfinite(map.distance[i])) k.nearSamples.push_back(static_cast<int>(i));
  k.nearClosest.resize(static_cast<Eigen::Index>(k.nearSamples.size()), 3);
  for (std::size_t r = 0; r < k.nearSamples.size(); ++r)
    k.nearClosest.row(static_cast<Eigen::Index>(r)) = map.closest.row(k.nearSamples[r]);
  return k;
}

DistanceMap expandMap(const Eigen::MatrixX3d& samples, const Eigen::MatrixX3d& sampleNormals, const RigidTransform& pose,
                      const KeptMap& kept) {
  const Eigen::Index n = kept.distance.size();
  if (samples.rows() != n || sampleNormals.rows() != n)
    CARPUS_THROW_INPUT("kept distance map of ", n, " samples: got ", samples.rows(), " samples and ",
                       sampleNormals.rows(), " normals");
  if (kept.nearClosest.rows() != static_cast<Eigen::Index>(kept.nearSamples.size()))
    CARPUS_THROW_INPUT("kept distance map: ", kept.nearSamples.size(), " near samples but ", kept.nearClosest.rows(),
                       " closest points");
  // The start distanceMap has, so the same bits.
  DistanceMap m = internal::unmeasuredMap(samples, sampleNormals, pose, kept.maxDistance);
  m.penetrating = kept.penetrating;
  m.distance = kept.distance;
  m.normalDistance = kept.normalDistance;
  for (std::size_t r = 0; r < kept.nearSamples.size(); ++r) {
    const int i = kept.nearSamples[r];
    if (i < 0 || i >= n) CARPUS_THROW_INPUT("kept distance map: near sample ", i, " out of range [0, ", n, ")");
    m.nearest[i] = 0;
    m.closest.row(i) = kept.nearClosest.row(static_cast<Eigen::Index>(r));
  }
  return m;
}

DistanceMap expandMap(const Scene& scene, const PairResult& r) {
  if (!r.map) CARPUS_THROW_INPUT("distance map: the analysis kept no distance maps (AnalysisOptions::keepMaps)");
  if (r.a < 0 || r.a >= static_cast<int>(scene.bones.size()) || r.position < 0 ||
      r.position >= static_cast<int>(scene.poses.size()))
    CARPUS_THROW_INPUT("distance map: result (position ", r.position, ", bone ", r.a, ") is not of this scene");
  const Bone& a = scene.bones[static_cast<std::size_t>(r.a)];
  return expandMap(a.samples(), a.sampleNormals(), scene.poses[static_cast<std::size_t>(r.position)][static_cast<std::size_t>(r.a)],
                   *r.map);
}

SceneAnalysis analyzeScene(const Scene& scene, const AnalysisOptions& options) {
  scene.validate();
  SceneAnalysis out;
  auto t0 = std::chrono::steady_clock::now();
  out.pairs = scene.pairs;
  if (scene.autoPairs && out.pairs.empty()) {
    out.pairs = findPairs(scene, scene.autoPairDistance, options.threads);
    out.pairSearchSeconds = since(t0);
  }
  t0 = std::chrono::steady_clock::now();
  const int np = static_cast<int>(scene.positions.size()), nk = static_cast<int>(out.pairs.size());
  const int total = np * nk;
  out.results.resize(static_cast<std::size_t>(total));
  std::vector<long long> near(static_cast<std::size_t>(total), 0);
  std::vector<std::array<double, 4>> stageSeconds(static_cast<std::size_t>(total), {0, 0, 0, 0});
  std::atomic<int> done{0};
  std::mutex progressMutex;
  parallelTasks(total, options.threads, [&](int task) {
    const int p = task / nk, k = task % nk;
    const auto [a, b] = out.pairs[k];
    const PosedBone A{&scene.bones[a], scene.poses[p][a]}, B{&scene.bones[b], scene.poses[p][b]};
    DistanceMapOptions o;
    o.maxDistance = scene.maxDistance;
    o.alongNormal = scene.alongNormal;
    o.threads = 1;
    o.warmStarts = options.warmStarts;
    auto& stage = stageSeconds[static_cast<std::size_t>(task)];
    auto ts = std::chrono::steady_clock::now();
    auto lap = [&](int stageIndex) {
      const auto now = std::chrono::steady_clock::now();
      stage[stageIndex] += std::chrono::duration<double>(now - ts).count();
      ts = now;
    };
    const DistanceMap map = distanceMap(A, {B}, o);
    lap(0);
    PairResult& r = out.results[task];
    r.position = p;
    r.a = a;
    r.b = b;
    r.minimum = closestPair(A, B, map);
    lap(1);
    r.penetrating = map.penetrating;
    near[task] = (map.nearest.array() >= 0).count();
    const RigidTransform toA = A.pose.inverse();
    const ContactField field(A, B, map);
    for (double t : scene.thresholds) {
      r.contacts.push_back(field.region(t));
      r.centroidsInA.push_back(r.contacts.back().area > 0 ? toA.apply(r.contacts.back().centroid) : Eigen::Vector3d::Zero());
    }
    lap(2);
    if (scene.targetArea) r.targetThreshold = field.thresholdForArea(*scene.targetArea);
    lap(3);
    if (options.keepMaps) r.map = std::make_shared<const KeptMap>(KeptMap::of(map));
    const int d = ++done;
    if (options.progress) {
      std::lock_guard<std::mutex> lock(progressMutex);
      options.progress(d, total);
    }
  });
  out.seconds = since(t0);
  for (long long n : near) out.nearSamples += n;
  for (const auto& st : stageSeconds) {
    out.mapCpuSeconds += st[0];
    out.closestPairCpuSeconds += st[1];
    out.contactCpuSeconds += st[2];
    out.targetCpuSeconds += st[3];
  }
  for (const auto& [a, b] : out.pairs) out.samples += static_cast<long long>(np) * scene.bones[a].samples().rows();
  return out;
}

}  // namespace carpus::analysis

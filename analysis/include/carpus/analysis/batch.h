// Batch joint-space analysis of a scene: for every position and bone pair, the distance map of the
// pair's first bone against the second, the closest pair, the contact regions per threshold and
// the threshold for a target area; in parallel over (position, pair), results independent of the
// thread count. Outputs (tables, coloured meshes, pictures): report.h.
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include "carpus/analysis/joint_space.h"
#include "carpus/analysis/scene.h"

namespace carpus::analysis {

struct AnalysisOptions {
  int threads = 0;       ///< 0 = all cores
  bool keepMaps = true;  ///< keep every distance map in the result (needed for meshes and pictures)
  bool warmStarts = true;  ///< DistanceMapOptions::warmStarts (false: the cold reference path, same answers)
  /// Called after each finished (position, pair) with (done, total); from worker threads, serialised.
  std::function<void(int, int)> progress;
};

/// What the batch keeps of a pair's distance map (AnalysisOptions::keepMaps): everything a
/// DistanceMap of a against b holds except what a's samples give back (their posed points and
/// normals) and the warm-start sites; closest points only for the samples within the cut-off. About
/// an eighth of a DistanceMap's memory at the usual near fraction; expandMap rebuilds the full map.
struct KeptMap {
  Eigen::VectorXd distance;        ///< DistanceMap::distance (signed, mm; +inf beyond the cut-off)
  Eigen::VectorXd normalDistance;  ///< DistanceMap::normalDistance (empty unless the scene asks for it)
  std::vector<int> nearSamples;    ///< samples with a finite distance, ascending
  Eigen::MatrixX3d nearClosest;    ///< row k: the closest point on b of sample nearSamples[k], world frame
  int penetrating = 0;
  double maxDistance = 0;
  /// The compact form of `map` (a map against one other bone, as the batch computes).
  static KeptMap of(const DistanceMap& map);
  /// Bytes of its arrays (the memory a kept result holds for its map).
  std::size_t bytes() const {
    return sizeof(double) * static_cast<std::size_t>(distance.size() + normalDistance.size() + nearClosest.size()) +
           sizeof(int) * nearSamples.size();
  }
};

/// The DistanceMap `kept` came from, bit for bit except closestSites (empty): points and normals are
/// the samples and normals of bone a (in its own frame) moved by its pose in the position. Throws
/// InvalidInput when their row count is not the map's.
DistanceMap expandMap(const Eigen::MatrixX3d& samples, const Eigen::MatrixX3d& sampleNormals, const RigidTransform& pose,
                      const KeptMap& kept);

struct PairResult {
  int position = 0;
  int a = 0, b = 0;                    ///< bone indices; measured on a
  ClosestPair minimum;                 ///< min distance and where (world frame of the position)
  std::vector<ContactRegion> contacts; ///< one per scene threshold, in order (world frame; ContactField)
  std::vector<Eigen::Vector3d> centroidsInA;  ///< contact centroids in a's reference frame (its path across positions)
  std::optional<double> targetThreshold;      ///< threshold giving the scene's target area
  int penetrating = 0;                 ///< samples of a inside b
  std::shared_ptr<const KeptMap> map;  ///< with keepMaps; expandMap(scene, result) gives the DistanceMap
};

struct SceneAnalysis {
  std::vector<std::pair<int, int>> pairs;  ///< pairs analysed (given, or found)
  /// results[p * pairs.size() + k]: position p, pair k.
  std::vector<PairResult> results;
  double pairSearchSeconds = 0;  ///< finding pairs (auto)
  double seconds = 0;            ///< distance maps and contacts
  long long samples = 0;         ///< sample points queried
  long long nearSamples = 0;     ///< of those, within the cut-off (refined on the exact surface)
  /// Thread time per stage, summed over all (position, pair) tasks, s: distance maps, closest pairs,
  /// contact regions at the thresholds, threshold for the target area.
  double mapCpuSeconds = 0, closestPairCpuSeconds = 0, contactCpuSeconds = 0, targetCpuSeconds = 0;
  const PairResult& at(int position, int pair) const { return results[position * pairs.size() + pair]; }
};

/// Pairs (a < b in scene order) whose bones come closer than `distance` mm in some position
/// (exact distances from every sample of a). Deterministic.
std::vector<std::pair<int, int>> findPairs(const Scene& scene, double distance, int threads = 0);

/// The full distance map of a result analysed with keepMaps (expandMap with bone a's samples and
/// pose). Throws InvalidInput when the result kept no map or does not fit the scene.
DistanceMap expandMap(const Scene& scene, const PairResult& result);

/// Runs the analysis (scene.validate() first). Throws InvalidInput for an invalid scene.
SceneAnalysis analyzeScene(const Scene& scene, const AnalysisOptions& options = {});

}  // namespace carpus::analysis

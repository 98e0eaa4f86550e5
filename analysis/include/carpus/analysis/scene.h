// A joint-space scene: bones (fitted surfaces or plain meshes), a pose per bone per wrist position,
// the bone pairs to analyse (given, or found by proximity) and the analysis settings; read from a
// scene description file (JSON, layout in docs/analysis.md) or built in code (the demo).
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "carpus/analysis/bone.h"
#include "carpus/kinematics/rigid_transform.h"

namespace carpus::analysis {

struct Scene {
  std::vector<Bone> bones;                       ///< distinct names
  std::vector<std::string> positions;            ///< wrist positions, in file order
  /// poses[p][b]: pose of bone b in position p (identity where the file gives none).
  std::vector<std::vector<kinematics::RigidTransform>> poses;
  /// Pairs (a, b) of bone indices, measured on a. Empty with autoPairs: found by proximity.
  std::vector<std::pair<int, int>> pairs;
  bool autoPairs = false;
  double autoPairDistance = 3.0;                 ///< mm: a pair is kept when closer than this in some position
  std::vector<double> thresholds{1.0, 2.0};      ///< contact thresholds, mm
  std::optional<double> targetArea;              ///< mm^2: also report the threshold giving this area
  double maxDistance = 5.0;                      ///< distance-map cut-off, mm
  bool alongNormal = false;                      ///< also distances along A's normals
  std::vector<std::string> warnings;             ///< e.g. bones a Motion file has no pose for

  int boneIndex(const std::string& name) const;  ///< throws InvalidInput "unknown bone 'x'; known bones: ..."
  int positionIndex(const std::string& name) const;
  /// Checks the structure (sizes, pair indices, thresholds < maxDistance, ...); throws InvalidInput.
  void validate() const;
};

struct SceneReadOptions {
  BoneOptions bone;  ///< sampling of smooth bones (the file's "resolution" overrides bone.resolution)
};

/// Reads a scene description (JSON; paths relative to the file):
///   {"bones": {"lun": {"surface": "lun.surface"}, "cap": {"mesh": "cap.ply"}},
///    "positions": {"neutral": {}, "p1": {"motion": "Motion01.dat"},
///                  "p2": {"poses": {"lun": [[r00, r01, r02, t0], ..., [0, 0, 0, 1]]}}},
///    "pairs": [["lun", "cap"]] | "auto", "thresholds_mm": [1, 2]}
/// optional: "target_area_mm2", "max_distance_mm", "auto_pair_distance_mm", "resolution",
/// "along_normal". Every error names the file and the JSON path (e.g. positions.p2.poses.lun).
Scene readScene(const std::string& path, const SceneReadOptions& options = {});
/// The same from text; `source` names the file in messages and `baseDir` resolves relative paths.
Scene parseScene(const std::string& text, const std::string& source, const std::string& baseDir,
                 const SceneReadOptions& options = {});

}  // namespace carpus::analysis

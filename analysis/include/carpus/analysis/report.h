// Outputs of a scene analysis: the results table (JSON and CSV), per pair per position coloured
// meshes (PLY with per-vertex properties, VTK legacy polydata with point-data arrays for ParaView
// and 3D Slicer) and PNG pictures of the distance maps. Layouts: docs/analysis.md.
#pragma once

#include <string>

#include "carpus/analysis/batch.h"

namespace carpus::analysis {

/// The results as JSON text:
/// {"positions": [...], "bones": [...], "pairs": [["a", "b"], ...], "thresholds_mm": [...],
///  "max_distance_mm": .., "results": [{"position", "pair", "min_distance_mm", "closest_point_a",
///  "closest_point_b", "interpenetrating", "penetrating_samples", "contacts": [{"threshold_mm",
///  "area_mm2", "centroid", "centroid_in_a", "mean_distance_mm"}], "threshold_for_target_mm"}],
///  "contact_paths": [{"pair", "threshold_mm", "positions", "centroids_in_a", "areas_mm2"}],
///  "timing": {...}}. Infinite distances (no contact within the cut-off) are null.
std::string resultsJson(const Scene& scene, const SceneAnalysis& analysis);
/// One row per (position, pair): position,bone_a,bone_b,min_distance_mm,interpenetrating, then per
/// threshold T: area_T_mm2,centroid_T_x,centroid_T_y,centroid_T_z; then threshold_for_target_mm.
std::string resultsCsv(const Scene& scene, const SceneAnalysis& analysis);

struct ReportOptions {
  bool meshes = true;     ///< maps/<position>_<a>_<b>.ply and .vtk
  bool pictures = true;   ///< pictures/<position>_<a>_<b>.png
  int pictureWidth = 640, pictureHeight = 480;
  double pictureRange = 3.0;  ///< colour scale 0 .. this many mm
};

/// The coloured mesh of one result: bone a's sample triangles in the position's pose with
/// properties distance_mm (capped at the cut-off), far (1 beyond the cut-off), inside (1 inside
/// b) and, when computed, normal_distance_mm (capped). Needs the result's distance map.
PolygonMesh resultMesh(const Scene& scene, const SceneAnalysis& analysis, const PairResult& result);

/// Writes results.json, results.csv, and (options) the meshes and pictures into `dir` (created).
/// Everything is computed before the first file is written; each file is written atomically.
/// Returns the list of files written. Throws InvalidInput naming the path on I/O errors.
std::vector<std::string> writeReport(const std::string& dir, const Scene& scene, const SceneAnalysis& analysis,
                                     const ReportOptions& options = {});

}  // namespace carpus::analysis

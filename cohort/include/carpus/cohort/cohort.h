// Cohorts: many subjects, each a wrist scene (a scene file, or raw inputs: per bone a fitted
// surface, a mesh, or a point cloud fitted here with a generator; Motion files or pose files per
// position), run through the joint-space analysis, resumably, with cohort tables (per subject,
// position and pair; summary statistics across subjects) and shape statistics per bone type.
// The layer above analysis and fit (it fits raw inputs): cohort uses fit, kinematics, analysis.
// The unit of work is one subject (runSubject), so the same code runs on one machine (runCohort,
// parallel over subjects) and on a distributed engine (the Python package's Dask runner calls
// runSubject per task, then summarizeCohort). docs/cohort.md.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "carpus/analysis/scene.h"
#include "carpus/analysis/shape_stats.h"

namespace carpus::cohort {

/// One bone of a subject given by raw inputs: exactly one of surface, mesh, points.
struct BoneInput {
  std::string name;       ///< bone name (as in Motion files: rad, uln, sca, lun, ...)
  std::string type;       ///< bone type for shape statistics (default: the name)
  std::string surface;    ///< carpus surface file
  std::string mesh;       ///< triangle/polygon mesh (any format carpus reads)
  std::string points;     ///< point cloud (any format carpus reads), fitted with `generator`
  std::string generator;  ///< generator polyhedron for `points` (default: the cohort's generator for the type)
};

/// One subject: a scene file, or bones + positions.
struct SubjectInput {
  std::string id;                 ///< distinct, [A-Za-z0-9._-]+ (it names the output folder)
  std::string scene;              ///< scene description (analysis/scene.h); when set, bones/positions are empty
  std::vector<BoneInput> bones;
  /// Positions in order: name -> Motion file or pose file (JSON/CSV of kinematics/pose_io.h); an
  /// empty path is the reference position (every bone at identity).
  std::vector<std::pair<std::string, std::string>> positions;
};

/// A cohort description (all paths absolute after reading).
struct Cohort {
  std::string source;                          ///< the file it was read from (messages)
  std::vector<SubjectInput> subjects;
  /// Analysis settings for raw-input subjects (scene-file subjects carry their own): pairs as
  /// bone-name pairs, or empty with autoPairs.
  std::vector<std::pair<std::string, std::string>> pairs;
  bool autoPairs = true;
  double autoPairDistance = 3.0;
  std::vector<double> thresholds{1.0, 2.0};
  std::optional<double> targetArea;
  double maxDistance = 5.0;
  int resolution = 8;                          ///< sampling of smooth bones
  int fitLevels = 3;                           ///< fits of point-cloud bones
  std::vector<std::pair<std::string, std::string>> generators;  ///< bone type -> generator file
  bool shapeStatistics = true;                 ///< per bone type with >= 3 subjects sharing a generator
};

/// Reads a cohort description, JSON or CSV (by extension; layouts in docs/cohort.md):
///   {"subjects": [{"id": "s01", "scene": "s01/scene.json"},
///                 {"id": "s02", "bones": {"lun": {"points": "s02/lun.xyz", "generator": "g.obj"}, ...},
///                  "positions": {"neutral": "", "flex": "s02/Motion01.dat"}}],
///    "pairs": "auto" | [["lun", "cap"], ...], "thresholds_mm": [1, 2], "generators": {"lun": "..."},
///    "target_area_mm2", "max_distance_mm", "auto_pair_distance_mm", "resolution", "fit_levels",
///    "shape_statistics"}
/// CSV: header `subject,scene`, one row per subject (paths relative to the file). Every error names
/// the file and the subject / JSON path / line. Does not open the subjects' own input files.
Cohort readCohort(const std::string& path);
Cohort parseCohortJson(const std::string& text, const std::string& source, const std::string& baseDir);

struct RunOptions {
  int threads = 0;            ///< runCohort: subjects in parallel (0 = all cores); results do not depend on it
  bool force = false;         ///< redo finished subjects too
  bool pictures = false;      ///< per-subject PNG pictures (report.h)
  bool meshes = false;        ///< per-subject coloured meshes
  /// Progress lines ("s03 done in 4.2 s", "s04 failed: ..."), serialised; may be empty.
  std::function<void(const std::string&)> progress;
};

enum class SubjectStatus { Done, Skipped, Failed };

struct SubjectResult {
  std::string id;
  SubjectStatus status = SubjectStatus::Failed;  ///< Skipped: finished in an earlier run, inputs unchanged
  std::string error;           ///< Failed: the message (names the file and what is wrong)
  double seconds = 0;          ///< work of this run (0 when skipped)
  std::string folder;          ///< DIR/subjects/<id>
  std::vector<std::string> warnings;  ///< Done: e.g. a fit that stopped at its iteration limit, pairs skipped
};

/// Runs one subject into DIR/subjects/<id>/: the fits (<bone>.surface, fit_<bone>.json), the scene
/// it analysed (scene.json), results.json / results.csv (analysis/report.h), status.json (written
/// last; holds the inputs' fingerprint). Work happens in DIR/subjects/<id>.partial, renamed when
/// complete, so a folder without status.json never exists and an interrupted subject leaves only
/// a .partial folder that the next run removes and redoes. A finished subject whose inputs have
/// the same fingerprint (sizes and contents hash of every input file) is skipped unless `force`. A
/// failure (missing or bad file, a fit that ends in NumericalIssue, ...) is returned as Failed with
/// its message and recorded in DIR/subjects/<id>.failed.json (removed when the subject later
/// succeeds; an earlier finished folder of the subject is removed, its results no longer match the
/// inputs); it never throws for the subject's own inputs. A fit that stops at its iteration limit
/// (NoConvergence) is kept, with a warning. Single-threaded inside (deterministic, bit for bit).
/// Throws InvalidInput only when `subject` is out of range.
SubjectResult runSubject(const Cohort& cohort, int subject, const std::string& dir,
                         const RunOptions& options = {});

struct CohortSummary {
  std::vector<SubjectResult> subjects;   ///< in cohort order
  int done = 0, skipped = 0, failed = 0;
  int notRun = 0;                         ///< subjects with neither results nor a recorded failure in DIR
  std::vector<std::string> shapeTypes;    ///< bone types with a shape model
  std::vector<std::string> notes;         ///< e.g. bone types skipped by the shape statistics, and why
  std::vector<std::string> files;         ///< files written by summarizeCohort
  double seconds = 0;
};

/// Gathers the finished subjects' results in DIR into: cohort_results.csv (subject, position, pair,
/// min distance, area and centroid per threshold, threshold for the target area), cohort_summary.csv
/// (per position, pair and measure: n, mean, SD, min, max across subjects), cohort.json (every
/// subject's status and error, the tables as JSON), shape/<type>/ (writeShapeReport) and
/// report.html. Tables hold no timings, so two runs of the same cohort give identical files.
/// `results` gives the statuses of this run (from runSubject); subjects absent from it are read
/// from DIR.
CohortSummary summarizeCohort(const Cohort& cohort, const std::string& dir,
                              const std::vector<SubjectResult>& results, const RunOptions& options = {});

/// runSubject for every subject (in parallel), then summarizeCohort.
CohortSummary runCohort(const Cohort& cohort, const std::string& dir, const RunOptions& options = {});

/// A phantom cohort for tests, benchmarks and trying carpus out: `subjects` phantom wrists whose
/// bones vary in size and proportions (two known modes per bone type, scores written to
/// truth.csv), CT-style point clouds of the chosen bones in the reference position, the phantom
/// generator of each bone type, Motion files for the chosen positions, and cohort.json. Writes into
/// `dir`; returns the path of cohort.json.
struct PhantomCohortOptions {
  int subjects = 12;
  std::vector<std::string> bones{"sca", "lun", "cap"};
  std::vector<std::string> positions{"neutral", "flex20", "ext20"};
  double sliceMm = 1.0, spacingMm = 0.2, noiseMm = 0.02;
  double modeAmount = 0.06;   ///< SD of the two mode scores (relative stretch); scores clamped to +-2 SD
  std::uint64_t seed = 1;
  std::vector<int> brokenSubjects;  ///< subjects (0-based) whose first point cloud is written corrupt (tests)
  int fitLevels = 3;          ///< written to cohort.json ("fit_levels")
  int resolution = 8;         ///< written to cohort.json ("resolution")
};
std::string writePhantomCohort(const std::string& dir, const PhantomCohortOptions& options = {});

}  // namespace carpus::cohort

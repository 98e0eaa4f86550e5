// carpus fit POINTS --generator G -o SURFACE: the hierarchical fit of a manifold surface.
#include <iostream>
#include <memory>

#include "carpus/fit/fit.h"
#include "carpus/surface/atomic_file.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/point_cloud_io.h"
#include "carpus/surface/surface_io.h"
#include "commands.h"

namespace carpus::cli {
namespace {

struct FitArgs {
  std::string points, generator, output, report, scheme = "robust", k = "2";
  int levels = 3, refinement = 1, threads = 0, maxIterations = fit::FitOptions{}.maxIterations;
  double boundaryWeight = fit::FitOptions{}.boundaryWeight;
  double grossOutlierFactor = fit::FitOptions{}.grossOutlierFactor;
  bool quiet = false, dense = false, shapePrior = false;
  bool refinementGiven = false;
  int level3Iterations = -1;  // -1: the preset's (0 by default, 1 with --dense)
};

nlohmann::json levelJson(const fit::LevelReport& r) {
  return {{"level", r.level},   {"iterations", r.iterations}, {"seconds", r.seconds}, {"mean_mm", r.meanMm},
          {"rms_mm", r.rmsMm},  {"p95_mm", r.p95Mm},          {"max_mm", r.maxMm},    {"ci95_mm", r.ci95Mm},
          {"patches_fitted", r.patchesFitted}};
}

int runFit(const FitArgs& a) {
  checkOutputPath(a.output);
  if (!a.report.empty()) checkOutputPath(a.report);
  // A mesh file is read once: its vertices are the points, and its boundary vertices (a bone cut at
  // the field of view) guide an open generator's boundary.
  const bool meshInput = isMeshFileExtension(a.points);
  PolygonMesh mesh;
  if (meshInput) mesh = readMesh(a.points);
  const Eigen::MatrixX3d X = meshInput ? mesh.vertices : readPointCloud(a.points);
  const Polyhedron G = readPolyhedron(a.generator);
  fit::FitOptions o = a.dense ? fit::denseScanOptions() : fit::FitOptions{};
  int dataBoundaryPoints = 0;
  if (meshInput && !G.topology.isClosed()) {
    const std::vector<int> b = boundaryVertexIndices(mesh);
    o.dataBoundary.resize(static_cast<Eigen::Index>(b.size()), 3);
    for (std::size_t k = 0; k < b.size(); ++k) o.dataBoundary.row(static_cast<Eigen::Index>(k)) = X.row(b[k]);
    dataBoundaryPoints = static_cast<int>(b.size());
  }
  o.levels = a.levels;
  o.scheme = a.scheme == "seed" ? fit::Scheme::Seed : fit::Scheme::Robust;
  o.surface.k = parseContinuity(a.k);
  if (!a.dense || a.refinementGiven) o.surface.levels = a.refinement;
  o.threads = a.threads;
  o.boundaryWeight = a.boundaryWeight;
  o.maxIterations = a.maxIterations;
  if (a.level3Iterations >= 0) o.level3Iterations = a.level3Iterations;
  o.shapePrior = a.shapePrior;
  o.grossOutlierFactor = a.grossOutlierFactor;
  if (!a.quiet) o.progress = [](const std::string& line) { std::cerr << "carpus fit: " << line << std::endl; };
  const fit::FitResult r = [&] {
    try {
      return fitSurface(X, G, o);
    } catch (const InvalidInput& e) {  // name the file: the fit's messages name only rows and options
      throw InvalidInput(a.points + ": " + e.what());
    }
  }();
  if (r.status == Status::NumericalIssue) throw InvalidInput(a.points + ": fit failed: " + r.message);
  nlohmann::json j;
  j["points"] = a.points;
  j["generator"] = a.generator;
  j["output"] = a.output;
  j["status"] = toString(r.status);
  if (!r.message.empty()) j["message"] = r.message;
  j["count"] = X.rows();
  j["scheme"] = a.scheme == "seed" ? "seed" : "robust";
  j["seconds"] = r.seconds;
  nlohmann::json levels = nlohmann::json::array();
  for (const auto& l : r.levels) levels.push_back(levelJson(l));
  j["levels"] = levels;
  j["final"] = levelJson(r.final);
  j["data_boundary_points"] = dataBoundaryPoints;
  j["uncovered_fraction"] = r.uncoveredFraction;
  j["uncovered_distance_mm"] = r.uncoveredDistanceMm;
  j["gross_outliers"] = r.grossOutliers.size();
  j["gross_outlier_points"] = r.grossOutliers;
  j["warnings"] = r.warnings;
  for (const std::string& w : r.warnings) std::cerr << "carpus fit: warning: " << a.points << ": " << w << std::endl;
  writeSurface(a.output, r.surface);
  if (!a.report.empty()) writeFileAtomically(a.report, [&](std::ostream& os) { os << j.dump(2) << '\n'; });
  printJson(j);
  return 0;
}

CommandRunner setupFit(CLI::App& app) {
  auto a = std::make_shared<FitArgs>();
  app.add_option("points", a->points, "Points: .xyz/.csv/.pts/.txt text or a mesh file (its vertices)")
      ->required()
      ->type_name("POINTS");
  app.add_option("-g,--generator", a->generator, "Generator polyhedron (.obj .off .ply .stl .vtk)")
      ->required()
      ->type_name("G");
  app.add_option("-o,--output", a->output, "Fitted surface file (.surface)")->required()->type_name("SURFACE");
  app.add_option("--report", a->report, "Per-level report as JSON (levels, final)")->type_name("R.json");
  app.add_option("--levels", a->levels, "Fit levels: 1 generator, 2 + manifold vertices, 3 + control points")
      ->check(CLI::Range(1, 3))
      ->capture_default_str();
  app.add_option("--scheme", a->scheme,
                 "seed: the paper's projection + per-patch least squares; robust (alias sdm): global "
                 "damped robust solves (default)")
      ->check(CLI::IsMember({"seed", "robust", "sdm"}))
      ->capture_default_str();
  app.add_option("--k", a->k, "Continuity C^k of the surface: an integer >= 1 or inf")
      ->check(continuityValidator())
      ->capture_default_str();
  app.add_option("--refinement", a->refinement, "Catmull-Clark steps from generator to manifold polyhedron")
      ->check(CLI::Range(1, 4))
      ->capture_default_str();
  app.add_option("--boundary-weight", a->boundaryWeight,
                 "Open generators (robust scheme): weight of the rows that pull the surface's boundary to the nearest "
                 "data, as a fraction of the data's weight; 0 = off")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--level3-iterations", a->level3Iterations,
                 "Level 3 takes this many iterations at most and then ends as converged; 0 = until the RMS change "
                 "is small (default 0; 1 with --dense)")
      ->check(CLI::Range(0, 1000));
  app.add_option("--gross-outlier-factor", a->grossOutlierFactor,
                 "Points farther from the aligned generator than this many times the median distance (and than "
                 "half the cloud's median radius) are left out of the fit as gross outliers, if at most 10% of the "
                 "points; 0 = fit every point")
      ->check(CLI::Range(0.0, 1e6))
      ->capture_default_str();
  app.add_option("--max-iterations", a->maxIterations, "Iterations per level at most")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  app.add_option("--threads", a->threads, "Threads (0 = all cores)")->check(CLI::Range(0, 1024));
  app.add_flag("--dense", a->dense,
               "Preset for one dense scan (mesh vertices, 10k-100k points): 2 refinement steps unless --refinement "
               "is given, point-to-plane levels 1-2 on even subsamples, coarse levels stopped early, one level-3 "
               "step (docs/fit.md)");
  app.add_flag("--shape-prior", a->shapePrior,
               "Robust scheme: keep the generator's curvature where data are missing (centroid constraints toward "
               "the generator's umbrella vectors instead of zero)");
  app.add_flag("-q,--quiet", a->quiet, "No progress lines on stderr");
  app.footer("Prints one line of JSON with status, levels and final (iterations, seconds, mean_mm, rms_mm, "
             "p95_mm, max_mm, ci95_mm); a progress line per level goes to stderr.");
  return [a, &app] {
    a->refinementGiven = app.count("--refinement") > 0;
    return runFit(*a);
  };
}

}  // namespace

CARPUS_REGISTER_COMMAND("fit", "Fit a manifold surface to a bone point cloud (hierarchical, 3 levels)", 40, setupFit);

}  // namespace carpus::cli

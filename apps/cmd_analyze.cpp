// carpus analyze SCENE.json -o DIR: joint-space analysis of a user's scene (bones, poses per
// position, pairs): distance maps, contact regions, closest pairs, for every pair in every
// position; DIR gets summary.json, results.json/.csv, maps/ (PLY, VTK) and pictures/ (PNG).
#include <filesystem>
#include <iostream>
#include <memory>

#include "carpus/analysis/batch.h"
#include "carpus/analysis/report.h"
#include "carpus/surface/atomic_file.h"
#include "commands.h"

namespace carpus::cli {
namespace {

struct AnalyzeArgs {
  std::string scene, output;
  int threads = 0;
  int resolution = 0;
  bool noMeshes = false, noPictures = false, quiet = false;
};

int runAnalyze(const AnalyzeArgs& a) {
  namespace fs = std::filesystem;
  checkOutputFolder(a.output);
  analysis::SceneReadOptions ro;
  if (a.resolution > 0) ro.bone.resolution = a.resolution;
  const analysis::Scene scene = analysis::readScene(a.scene, ro);
  for (const std::string& w : scene.warnings) std::cerr << "carpus analyze: warning: " << w << '\n';
  analysis::AnalysisOptions o;
  o.threads = a.threads;
  if (!a.quiet) {
    o.progress = [](int done, int total) {
      if (done == total || done % std::max(1, total / 20) == 0)
        std::cerr << "\rcarpus analyze: " << done << " / " << total << " pair-positions" << (done == total ? "\n" : "")
                  << std::flush;
    };
  }
  const analysis::SceneAnalysis result = analysis::analyzeScene(scene, o);
  analysis::ReportOptions rep;
  rep.meshes = !a.noMeshes;
  rep.pictures = !a.noPictures;
  // summary.json is the completion marker: removed before and written after every other file, so
  // a folder without it holds an interrupted run (rerun to complete it; docs/reliability.md).
  beginOutputWrites(a.output, "summary.json");
  const auto files = analysis::writeReport(a.output, scene, result, rep);
  nlohmann::json summary = nlohmann::json::parse(analysis::resultsJson(scene, result));
  summary["scene"] = a.scene;
  summary["files"] = files.size() + 1;
  nlohmann::json outputs = nlohmann::json::array();
  for (const std::string& f : files) outputs.push_back(fs::path(f).lexically_relative(a.output).generic_string());
  summary["outputs"] = outputs;
  const std::string summaryPath = (fs::path(a.output) / "summary.json").string();
  writeFileAtomically(summaryPath, [&](std::ostream& os) { os << summary.dump(2) << '\n'; });
  nlohmann::json brief;
  brief["scene"] = a.scene;
  brief["positions"] = scene.positions.size();
  brief["pairs"] = result.pairs.size();
  brief["results"] = result.results.size();
  brief["analysis_seconds"] = result.seconds;
  brief["summary"] = summaryPath;
  printJson(brief);
  return 0;
}

CommandRunner setupAnalyze(CLI::App& app) {
  auto a = std::make_shared<AnalyzeArgs>();
  app.add_option("scene", a->scene, "Scene description (JSON: bones, positions, pairs; docs/analysis.md)")
      ->required()
      ->type_name("SCENE.json");
  app.add_option("-o,--output", a->output, "Output folder (created)")->required()->type_name("DIR");
  app.add_option("--threads", a->threads, "Threads (0 = all cores)")->check(CLI::Range(0, 1024));
  app.add_option("--resolution", a->resolution, "Samples of smooth bones: tessellation cells per quad side (default 8)")
      ->check(CLI::Range(1, 64));
  app.add_flag("--no-meshes", a->noMeshes, "Do not write the coloured PLY/VTK maps");
  app.add_flag("--no-pictures", a->noPictures, "Do not render the PNG pictures");
  app.add_flag("-q,--quiet", a->quiet, "No progress line");
  return [a] { return runAnalyze(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("analyze", "Joint-space distances and contact regions of a scene across positions", 70,
                        setupAnalyze);

}  // namespace carpus::cli

// carpus cohort COHORT -o DIR: every subject of a cohort description (cohort/cohort.h) through the
// fits and the joint-space analysis, in parallel over subjects, resumably; then the cohort tables,
// shape statistics and report. carpus phantom-cohort -o DIR: writes a phantom cohort to try it on.
// docs/cohort.md, docs/cli.md.
#include <chrono>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>

#include "carpus/cohort/cohort.h"
#include "carpus/surface/error.h"
#include "commands.h"

namespace carpus::cli {
namespace {

/// Exit code when some subjects failed (the summary is still written).
constexpr int kSomeSubjectsFailed = 4;

struct CohortArgs {
  std::string cohort;
  std::string output;
  int threads = 0;
  bool force = false, pictures = false, meshes = false, quiet = false;
};

std::string fmt(double x, int digits) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(digits) << x;
  return os.str();
}

int runCohortCommand(const CohortArgs& a) {
  const auto t0 = std::chrono::steady_clock::now();
  const cohort::Cohort c = cohort::readCohort(a.cohort);  // bad description: exit 1 before any work
  checkOutputFolder(a.output);
  cohort::RunOptions o;
  o.threads = a.threads;
  o.force = a.force;
  o.pictures = a.pictures;
  o.meshes = a.meshes;
  if (!a.quiet) o.progress = [](const std::string& line) { std::cerr << "carpus cohort: " << line << std::endl; };
  const cohort::CohortSummary s = cohort::runCohort(c, a.output, o);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  double work = 0;
  for (const auto& r : s.subjects) work += r.seconds;
  // Subjects per minute of this run: the subjects computed (done or failed) over the wall time.
  const int computed = s.done + s.failed;
  const double perMinute = seconds > 0 ? 60.0 * computed / seconds : 0.0;
  if (!a.quiet) {
    for (const auto& note : s.notes) std::cerr << "carpus cohort: note: " << note << std::endl;
    std::cerr << "carpus cohort: " << s.subjects.size() << " subjects: " << s.done << " done, " << s.skipped
              << " skipped, " << s.failed << " failed in " << fmt(seconds, 1) << " s (" << fmt(perMinute, 1)
              << " subjects per minute); tables in " << a.output << std::endl;
  }
  nlohmann::json failed = nlohmann::json::array();
  for (const auto& r : s.subjects)
    if (r.status == cohort::SubjectStatus::Failed) failed.push_back({{"id", r.id}, {"error", r.error}});
  printJson({{"cohort", a.cohort},
             {"output", a.output},
             {"subjects", s.subjects.size()},
             {"done", s.done},
             {"skipped", s.skipped},
             {"failed", s.failed},
             {"failures", failed},
             {"shape_types", s.shapeTypes},
             {"notes", s.notes},
             {"files", s.files},
             {"seconds", seconds},
             {"subject_seconds", work},
             {"subjects_per_minute", perMinute}});
  return s.failed > 0 ? kSomeSubjectsFailed : 0;
}

CommandRunner setupCohort(CLI::App& app) {
  auto a = std::make_shared<CohortArgs>();
  app.add_option("COHORT", a->cohort, "Cohort description (.json or .csv; docs/cohort.md)")->required();
  app.add_option("-o,--output", a->output, "Output folder (created if missing)")->required()->type_name("DIR");
  app.add_option("--threads", a->threads, "Subjects in parallel (0 = all cores); results do not depend on it")
      ->check(CLI::Range(0, 1024));
  app.add_flag("--force", a->force, "Redo finished subjects too");
  app.add_flag("--pictures", a->pictures, "PNG pictures of every distance map and of the shape models");
  app.add_flag("--meshes", a->meshes, "Coloured meshes (PLY, VTK) of every distance map");
  app.add_flag("-q,--quiet", a->quiet, "No progress lines");
  app.footer("Writes DIR/subjects/<id>/ per subject, DIR/cohort_results.csv, cohort_summary.csv, cohort.json, "
             "report.html and shape/<type>/. Finished subjects are skipped on a rerun. Exit code 4 when some "
             "subjects failed (recorded in DIR/subjects/<id>.failed.json; the tables are still written).");
  return [a] { return runCohortCommand(*a); };
}

struct PhantomCohortArgs {
  std::string output;
  cohort::PhantomCohortOptions options;
  std::string bones = "sca,lun,cap";
  std::string positions = "neutral,flex20,ext20";
  std::string broken;
};

std::vector<std::string> splitList(const std::string& text, const std::string& option) {
  std::vector<std::string> items;
  std::string item;
  std::istringstream in(text);
  while (std::getline(in, item, ','))
    if (!item.empty()) items.push_back(item);
  if (items.empty()) throw UsageError(option + ": expected a comma-separated list, got '" + text + "'");
  return items;
}

int runPhantomCohort(PhantomCohortArgs& a) {
  a.options.bones = splitList(a.bones, "--bones");
  a.options.positions = splitList(a.positions, "--positions");
  if (!a.broken.empty())
    for (const std::string& b : splitList(a.broken, "--broken")) {
      try {
        a.options.brokenSubjects.push_back(std::stoi(b) - 1);
      } catch (const std::exception&) {
        throw UsageError("--broken: expected subject numbers (1-based), got '" + b + "'");
      }
    }
  checkOutputFolder(a.output);
  const std::string file = cohort::writePhantomCohort(a.output, a.options);
  printJson({{"output", a.output},
             {"cohort", file},
             {"subjects", a.options.subjects},
             {"bones", a.options.bones},
             {"positions", a.options.positions},
             {"truth", a.output + "/truth.csv"}});
  return 0;
}

CommandRunner setupPhantomCohort(CLI::App& app) {
  auto a = std::make_shared<PhantomCohortArgs>();
  app.add_option("-o,--output", a->output, "Output folder (created if missing)")->required()->type_name("DIR");
  app.add_option("--subjects", a->options.subjects, "Number of subjects")->check(CLI::Range(1, 10000))->capture_default_str();
  app.add_option("--bones", a->bones, "Bones (Motion-file names: rad uln sca lun trq pis tpd tpm cap ham mc1..mc5)")
      ->capture_default_str();
  app.add_option("--positions", a->positions,
                 "Positions (neutral flex20 flex40 ext20 ext40 rd10 rd20 ud10 ud25 dart)")
      ->capture_default_str();
  app.add_option("--seed", a->options.seed, "Seed of the shape scores and the scans")->capture_default_str();
  app.add_option("--mode-amount", a->options.modeAmount, "SD of the two stretch modes per bone type (relative)")
      ->check(CLI::Range(0.0, 0.1))
      ->capture_default_str();
  app.add_option("--spacing-mm", a->options.spacingMm, "Point spacing along the CT contours, mm")
      ->check(CLI::Range(0.05, 2.0))
      ->capture_default_str();
  app.add_option("--noise-mm", a->options.noiseMm, "Gaussian noise of the points, mm")
      ->check(CLI::Range(0.0, 0.5))
      ->capture_default_str();
  app.add_option("--fit-levels", a->options.fitLevels, "fit_levels written to cohort.json")
      ->check(CLI::Range(1, 3))
      ->capture_default_str();
  app.add_option("-r,--resolution", a->options.resolution, "resolution written to cohort.json")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  app.add_option("--broken", a->broken, "Subjects (1-based, comma-separated) whose first point cloud is corrupt");
  app.footer("Writes DIR/cohort.json, DIR/<id>/<bone>.xyz, generators/, motion/ and truth.csv (the mode scores). "
             "Run it with: carpus cohort DIR/cohort.json -o OUT");
  return [a] { return runPhantomCohort(*a); };
}

}  // namespace

CARPUS_REGISTER_COMMAND("cohort", "Many subjects: fits, joint space, cohort tables, shape statistics (resumable)", 3,
                        setupCohort);
CARPUS_REGISTER_COMMAND("phantom-cohort", "Write a phantom cohort (subjects with known shape modes) to try cohort on",
                        4, setupPhantomCohort);

}  // namespace carpus::cli

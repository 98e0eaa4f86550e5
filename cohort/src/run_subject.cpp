// One subject of a cohort: fingerprint of its inputs, skip when finished, otherwise the work in
// DIR/subjects/<id>.partial (fits, scene, analysis, report, status.json last) renamed into place.
// Resumability rules: docs/cohort.md.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <iomanip>
#include <set>
#include <sstream>
#include <tbb/task_arena.h>

#include "carpus/analysis/batch.h"
#include "carpus/analysis/report.h"
#include "carpus/cohort/cohort.h"
#include "carpus/fit/fit.h"
#include "carpus/kinematics/pose_io.h"
#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "carpus/surface/point_cloud_io.h"
#include "carpus/surface/polyhedron.h"
#include "carpus/surface/surface_io.h"
#include "cohort_internal.h"

namespace carpus::cohort {

namespace {

using Json = nlohmann::ordered_json;
using namespace detail;

constexpr const char* kStatusFormat = "carpus-cohort-subject";
constexpr int kStatusVersion = 1;

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

bool isPoseFile(const std::string& file) {
  const std::string ext = lower(fs::path(file).extension().string());
  return ext == ".json" || ext == ".csv";
}

// One input file: its role in the subject, size and content hash.
Json digest(const std::string& role, const std::string& file, const std::string& what) {
  const std::string bytes = readText(file, what);
  return Json{{"role", role}, {"size", bytes.size()}, {"hash", hashHex(bytes)}};
}

// The files a scene description refers to (bones' surfaces and meshes, positions' Motion files),
// as (role, path); nothing when the scene is not valid JSON (readScene reports that later).
std::vector<std::pair<std::string, std::string>> sceneInputs(const std::string& sceneFile, const std::string& text) {
  std::vector<std::pair<std::string, std::string>> files;
  Json j;
  try {
    j = Json::parse(text);
  } catch (const Json::exception&) {
    return files;
  }
  const fs::path base = fs::path(sceneFile).parent_path();
  auto resolve = [&](const Json& v) {
    fs::path p(v.get<std::string>());
    if (p.is_relative()) p = base / p;
    return p.lexically_normal().string();
  };
  if (j.is_object() && j.contains("bones") && j["bones"].is_object())
    for (const auto& [name, b] : j["bones"].items())
      if (b.is_object())
        for (const char* k : {"surface", "mesh"})
          if (b.contains(k) && b[k].is_string() && !b[k].get<std::string>().empty())
            files.emplace_back("scene.bones." + name + "." + k, resolve(b[k]));
  if (j.is_object() && j.contains("positions") && j["positions"].is_object())
    for (const auto& [name, p] : j["positions"].items())
      if (p.is_object() && p.contains("motion") && p["motion"].is_string() && !p["motion"].get<std::string>().empty())
        files.emplace_back("scene.positions." + name + ".motion", resolve(p["motion"]));
  return files;
}

Json settingsJson(const Cohort& c, const SubjectInput& s) {
  Json j;
  j["resolution"] = c.resolution;
  if (!s.scene.empty()) return j;  // a scene file carries its own analysis settings
  if (c.autoPairs) {
    j["pairs"] = "auto";
  } else {
    Json pairs = Json::array();
    for (const auto& [a, b] : c.pairs) pairs.push_back({a, b});
    j["pairs"] = pairs;
  }
  j["auto_pair_distance_mm"] = c.autoPairDistance;
  j["thresholds_mm"] = c.thresholds;
  if (c.targetArea) j["target_area_mm2"] = *c.targetArea;
  j["max_distance_mm"] = c.maxDistance;
  j["fit_levels"] = c.fitLevels;
  return j;
}

// The fingerprint of a subject: every input file's size and hash (by role, not by path, so a
// moved cohort folder keeps its results), the subject's structure and the settings that change
// its results. Throws InvalidInput naming a missing or unreadable file.
Json fingerprintJson(const Cohort& c, const SubjectInput& s) {
  Json j;
  j["format"] = kStatusFormat;
  j["version"] = kStatusVersion;
  j["settings"] = settingsJson(c, s);
  Json inputs = Json::array();
  if (!s.scene.empty()) {
    const std::string text = readText(s.scene, "the scene file");
    inputs.push_back(Json{{"role", "scene"}, {"size", text.size()}, {"hash", hashHex(text)}});
    for (const auto& [role, file] : sceneInputs(s.scene, text)) inputs.push_back(digest(role, file, "a file of the scene"));
  } else {
    for (const BoneInput& b : s.bones) {
      const std::string role = "bones." + b.name;
      const std::string type = "type " + b.type;
      if (!b.points.empty()) {
        inputs.push_back(digest(role + ".points (" + type + ")", b.points, "the point cloud of bone '" + b.name + "'"));
        inputs.push_back(digest(role + ".generator", b.generator, "the generator of bone '" + b.name + "'"));
      } else if (!b.mesh.empty()) {
        inputs.push_back(digest(role + ".mesh (" + type + ")", b.mesh, "the mesh of bone '" + b.name + "'"));
      } else {
        inputs.push_back(digest(role + ".surface (" + type + ")", b.surface, "the surface of bone '" + b.name + "'"));
      }
    }
    for (const auto& [name, file] : s.positions) {
      if (file.empty()) inputs.push_back(Json{{"role", "positions." + name}, {"reference", true}});
      else inputs.push_back(digest("positions." + name, file, "the pose file of position '" + name + "'"));
    }
  }
  j["inputs"] = inputs;
  return j;
}

// True when `folder` holds a finished subject with this fingerprint and at least the requested outputs.
bool isFinished(const fs::path& folder, const std::string& fingerprint, const RunOptions& o) {
  std::error_code ec;
  const fs::path status = folder / "status.json";
  if (!fs::is_regular_file(status, ec)) return false;
  try {
    const Json j = Json::parse(readText(status.string(), "status"));
    if (j.value("format", "") != kStatusFormat || j.value("version", 0) != kStatusVersion) return false;
    if (j.value("fingerprint", "") != fingerprint) return false;
    if (o.pictures && !j["outputs"].value("pictures", false)) return false;
    if (o.meshes && !j["outputs"].value("meshes", false)) return false;
    return true;
  } catch (const std::exception&) {
    return false;  // unreadable status: redo
  }
}

void writeJsonFile(const fs::path& file, const Json& j) {
  writeFileAtomically(file.string(), [&](std::ostream& os) { os << j.dump(2) << '\n'; });
}

Json matrixJson(const kinematics::RigidTransform& T) {
  const Eigen::Matrix4d M = T.toMatrix4();
  Json rows = Json::array();
  for (int r = 0; r < 4; ++r) rows.push_back({M(r, 0), M(r, 1), M(r, 2), M(r, 3)});
  return rows;
}

struct Work {
  Json bones = Json::array();  // status.json "bones": name, type, kind, smooth
  std::vector<std::string> warnings;
  std::vector<std::string> files;
  Json fits = Json::array();
  int positions = 0, pairs = 0;
};

// Raw inputs: fits and copies into `out`, then the scene description (scene.json) of the subject.
std::string buildRawScene(const Cohort& c, const SubjectInput& s, const fs::path& out, Work& w) {
  Json scene;
  scene["bones"] = Json::object();
  std::set<std::string> names;
  for (const BoneInput& b : s.bones) {
    names.insert(b.name);
    const std::string local = b.name + ".surface";
    if (!b.points.empty()) {
      const Eigen::MatrixX3d points = readPointCloud(b.points);
      const Polyhedron generator = readPolyhedron(b.generator);
      fit::FitOptions fo;
      fo.levels = c.fitLevels;
      fo.threads = 1;
      const fit::FitResult f = fit::fitSurface(points, generator, fo);
      if (f.status == Status::NumericalIssue)
        CARPUS_THROW_INPUT(b.points, ": the fit of bone '", b.name, "' failed (", toString(f.status), "): ", f.message);
      if (f.status != Status::Success)
        w.warnings.push_back("fit of bone '" + b.name + "': " + toString(f.status) + ": " + f.message);
      writeSurface((out / local).string(), f.surface);
      Json fj{{"bone", b.name},          {"type", b.type},        {"points", points.rows()},
              {"status", toString(f.status)}, {"message", f.message}, {"levels", c.fitLevels},
              {"mean_mm", f.final.meanMm}, {"rms_mm", f.final.rmsMm}, {"p95_mm", f.final.p95Mm},
              {"max_mm", f.final.maxMm},   {"seconds", f.seconds}};
      writeJsonFile(out / ("fit_" + b.name + ".json"), fj);
      w.fits.push_back(fj);
      w.files.push_back(local);
      w.files.push_back("fit_" + b.name + ".json");
      scene["bones"][b.name] = {{"surface", local}};
      w.bones.push_back({{"name", b.name}, {"type", b.type}, {"kind", "points"}, {"smooth", true}});
    } else if (!b.surface.empty()) {
      writeSurface((out / local).string(), readSurface(b.surface));
      w.files.push_back(local);
      scene["bones"][b.name] = {{"surface", local}};
      w.bones.push_back({{"name", b.name}, {"type", b.type}, {"kind", "surface"}, {"smooth", true}});
    } else {
      scene["bones"][b.name] = {{"mesh", b.mesh}};
      w.bones.push_back({{"name", b.name}, {"type", b.type}, {"kind", "mesh"}, {"smooth", false}});
    }
  }
  scene["positions"] = Json::object();
  for (const auto& [name, file] : s.positions) {
    if (file.empty()) {
      scene["positions"][name] = Json::object();
    } else if (!isPoseFile(file)) {
      scene["positions"][name] = {{"motion", file}};
    } else {
      const kinematics::PoseSeries series = lower(fs::path(file).extension().string()) == ".json"
                                                ? kinematics::readPosesJson(file)
                                                : kinematics::readPosesCsv(file);
      std::string position = name;
      if (!series.hasPosition(name)) {
        if (series.positionNames().size() != 1) {
          std::string known;
          for (const auto& p : series.positionNames()) known += (known.empty() ? "" : ", ") + p;
          CARPUS_THROW_INPUT(file, ": no position '", name, "' (positions: ", known,
                             "); a pose file with another name must hold exactly one position");
        }
        position = series.positionNames()[0];
      }
      Json poses = Json::object();
      std::vector<std::string> missing;
      for (const BoneInput& b : s.bones) {
        if (series.hasPose(b.name, position)) poses[b.name] = matrixJson(series.pose(b.name, position));
        else missing.push_back(b.name);
      }
      if (!missing.empty()) {
        std::string list;
        for (const auto& m : missing) list += (list.empty() ? "" : ", ") + m;
        w.warnings.push_back(file + ": no pose for " + list + " in position '" + position + "'; left at identity");
      }
      scene["positions"][name] = {{"poses", poses}};
    }
  }
  if (c.autoPairs) {
    scene["pairs"] = "auto";
  } else {
    Json pairs = Json::array();
    for (const auto& [a, b] : c.pairs) {
      if (names.count(a) && names.count(b)) pairs.push_back({a, b});
      else w.warnings.push_back("pair " + a + "-" + b + " skipped: the subject has no bone '" + (names.count(a) ? b : a) + "'");
    }
    if (pairs.empty()) CARPUS_THROW_INPUT(c.source, ": subject '", s.id, "': none of the cohort's pairs has both bones");
    scene["pairs"] = pairs;
  }
  scene["thresholds_mm"] = c.thresholds;
  if (c.targetArea) scene["target_area_mm2"] = *c.targetArea;
  scene["max_distance_mm"] = c.maxDistance;
  scene["auto_pair_distance_mm"] = c.autoPairDistance;
  scene["resolution"] = c.resolution;
  return scene.dump(2) + "\n";
}

// A scene-file subject: its smooth bones copied into `out` and the scene rewritten to use them
// (meshes and Motion files by absolute path).
std::string rewriteScene(const SubjectInput& s, const analysis::Scene& parsed, const fs::path& out, Work& w) {
  Json j = Json::parse(readText(s.scene, "the scene file"));
  const fs::path base = fs::path(s.scene).parent_path();
  auto absolute = [&](const Json& v) {
    fs::path p(v.get<std::string>());
    if (p.is_relative()) p = base / p;
    return fs::absolute(p).lexically_normal().string();
  };
  for (const analysis::Bone& b : parsed.bones) {
    if (!isSafeName(b.name()))
      CARPUS_THROW_INPUT(s.scene, ": bones.", b.name(), ": a cohort needs bone names of letters, digits, '.', '_' or '-'");
    Json& bj = j["bones"][b.name()];
    if (b.surface()) {
      const std::string local = b.name() + ".surface";
      writeSurface((out / local).string(), *b.surface());
      w.files.push_back(local);
      bj = {{"surface", local}};
    } else {
      bj["mesh"] = absolute(bj["mesh"]);
    }
    w.bones.push_back({{"name", b.name()}, {"type", b.name()}, {"kind", b.surface() ? "surface" : "mesh"},
                       {"smooth", b.surface() != nullptr}});
  }
  for (auto& [name, p] : j["positions"].items())
    if (p.contains("motion")) p["motion"] = absolute(p["motion"]);
  return j.dump(2) + "\n";
}

using Clock = std::chrono::steady_clock;

std::string seconds1(double s) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(1) << s;
  return os.str();
}

SubjectResult runSubjectHere(const Cohort& cohort, int subject, const std::string& dir, const RunOptions& options) {
  if (subject < 0 || subject >= static_cast<int>(cohort.subjects.size()))
    CARPUS_THROW_INPUT("runSubject: subject index ", subject, " out of range [0, ", cohort.subjects.size(), ")");
  const SubjectInput& s = cohort.subjects[subject];
  const auto t0 = Clock::now();
  SubjectResult r;
  r.id = s.id;
  const fs::path final = subjectFolder(dir, s.id), partial = partialFolder(dir, s.id), failed = failedFile(dir, s.id);
  r.folder = final.string();
  auto say = [&](const std::string& line) {
    if (options.progress) options.progress(line);
  };
  std::string fingerprint;
  std::error_code ec;
  try {
    fs::create_directories(subjectsFolder(dir), ec);
    if (ec) CARPUS_THROW_INPUT(subjectsFolder(dir).string(), ": cannot create the folder: ", ec.message());
    const Json fp = fingerprintJson(cohort, s);
    fingerprint = hashHex(fp.dump());
    if (fs::exists(partial, ec)) fs::remove_all(partial, ec);  // an interrupted earlier run
    if (!options.force && isFinished(final, fingerprint, options)) {
      fs::remove(failed, ec);
      r.status = SubjectStatus::Skipped;
      say(s.id + " skipped (finished earlier, inputs unchanged)");
      return r;
    }
    fs::create_directories(partial, ec);
    if (ec) CARPUS_THROW_INPUT(partial.string(), ": cannot create the folder: ", ec.message());

    Work w;
    analysis::SceneReadOptions ro;
    ro.bone.resolution = cohort.resolution;
    std::string sceneText;
    analysis::Scene scene;
    if (!s.scene.empty()) {
      scene = analysis::readScene(s.scene, ro);
      sceneText = rewriteScene(s, scene, partial, w);
    } else {
      sceneText = buildRawScene(cohort, s, partial, w);
      scene = analysis::parseScene(sceneText, (final / "scene.json").string(), partial.string(), ro);
    }
    for (const auto& warning : scene.warnings) w.warnings.push_back(warning);
    writeFileAtomically((partial / "scene.json").string(), [&](std::ostream& os) { os << sceneText; });
    w.files.push_back("scene.json");

    analysis::AnalysisOptions ao;
    ao.threads = 1;
    ao.keepMaps = options.pictures || options.meshes;
    const analysis::SceneAnalysis result = analysis::analyzeScene(scene, ao);
    analysis::ReportOptions rep;
    rep.meshes = options.meshes;
    rep.pictures = options.pictures;
    for (const std::string& f : analysis::writeReport(partial.string(), scene, result, rep))
      w.files.push_back(fs::path(f).lexically_relative(partial).string());

    r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    Json status;
    status["format"] = kStatusFormat;
    status["version"] = kStatusVersion;
    status["id"] = s.id;
    status["fingerprint"] = fingerprint;
    status["inputs"] = fp["inputs"];
    status["settings"] = fp["settings"];
    status["outputs"] = {{"pictures", options.pictures}, {"meshes", options.meshes}};
    status["bones"] = w.bones;
    status["positions"] = scene.positions;
    status["pairs"] = static_cast<int>(result.pairs.size());
    status["fits"] = w.fits;
    status["warnings"] = w.warnings;
    status["files"] = w.files;
    status["seconds"] = r.seconds;
    writeJsonFile(partial / "status.json", status);  // last: the subject is complete

    fs::remove_all(final, ec);
    if (ec) CARPUS_THROW_INPUT(final.string(), ": cannot remove the earlier results: ", ec.message());
    fs::rename(partial, final, ec);
    if (ec) CARPUS_THROW_INPUT(final.string(), ": cannot move the finished subject into place: ", ec.message());
    fs::remove(failed, ec);
    r.status = SubjectStatus::Done;
    r.warnings = w.warnings;
    say(s.id + " done in " + seconds1(r.seconds) + " s" +
        (w.warnings.empty() ? "" : " (" + std::to_string(w.warnings.size()) + " warnings)"));
  } catch (const std::exception& e) {
    r.status = SubjectStatus::Failed;
    r.error = dynamic_cast<const InternalError*>(&e) ? std::string("internal error: ") + e.what() : e.what();
    r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    fs::remove_all(partial, ec);
    fs::remove_all(final, ec);  // earlier results no longer match the inputs
    try {
      Json fj{{"format", "carpus-cohort-failure"}, {"version", 1}, {"id", s.id}, {"error", r.error}};
      if (!fingerprint.empty()) fj["fingerprint"] = fingerprint;
      writeJsonFile(failed, fj);
    } catch (const std::exception&) {
      // The folder itself is unwritable: the error is in the result.
    }
    say(s.id + " failed: " + r.error);
  }
  return r;
}

}  // namespace

SubjectResult runSubject(const Cohort& cohort, int subject, const std::string& dir, const RunOptions& options) {
  // Single-threaded inside, also where the libraries parallelise internally (Embree's BVH builds,
  // the tessellation error bounds): a one-slot arena. Parallelism comes from running subjects side
  // by side (runCohort's arena, or one task per worker on Dask), which then never oversubscribes.
  tbb::task_arena arena(1);
  SubjectResult result;
  arena.execute([&] { result = runSubjectHere(cohort, subject, dir, options); });
  return result;
}

}  // namespace carpus::cohort

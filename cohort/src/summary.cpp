// Cohort tables (per subject, position and pair; summary statistics across subjects), cohort.json,
// shape statistics per bone type and report.html; runCohort over every subject in parallel.
// Nothing here depends on timings or thread counts, so reruns and distributed runs write identical
// files. Layouts: docs/cohort.md.
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>

#include "carpus/cohort/cohort.h"
#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "carpus/surface/surface_io.h"
#include "cohort_internal.h"

namespace carpus::cohort {

namespace {

using Json = nlohmann::ordered_json;
using namespace detail;

// One subject's state as the files say (or this run's result).
struct SubjectState {
  std::string id;
  std::string state = "not run";  // "ok", "failed", "not run"
  std::string error;
  Json status;   // status.json of a finished subject
  Json results;  // its results.json
};

// One row of cohort_results.csv: subject, position, pair and the measures by column name.
struct Row {
  std::string subject, position, a, b;
  std::map<std::string, double> values;  // non-finite values are absent
};

std::string htmlEscape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else if (c == '"') o += "&quot;";
    else o += c;
  }
  return o;
}

std::string fixed(double x, int digits) {
  if (!std::isfinite(x)) return "";
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(digits);
  os << x;
  return os.str();
}

Json parseJsonFile(const fs::path& file, const std::string& what) {
  const std::string text = readText(file.string(), what);
  try {
    return Json::parse(text);
  } catch (const Json::exception& e) {
    CARPUS_THROW_INPUT(file.string(), ": invalid JSON in ", what, ": ", e.what());
  }
}

SubjectState readState(const Cohort& cohort, const std::string& dir, std::size_t i,
                       const std::vector<SubjectResult>& results) {
  SubjectState st;
  st.id = cohort.subjects[i].id;
  const auto it = std::find_if(results.begin(), results.end(), [&](const SubjectResult& r) { return r.id == st.id; });
  std::error_code ec;
  const fs::path folder = subjectFolder(dir, st.id);
  bool finished = false;
  if (it != results.end()) {
    if (it->status == SubjectStatus::Failed) {
      st.state = "failed";
      st.error = it->error;
      return st;
    }
    finished = true;
  } else if (fs::is_regular_file(folder / "status.json", ec)) {
    finished = true;
  } else if (fs::is_regular_file(failedFile(dir, st.id), ec)) {
    st.state = "failed";
    try {
      st.error = parseJsonFile(failedFile(dir, st.id), "a failure record").value("error", "");
    } catch (const InvalidInput& e) {
      st.error = e.what();
    }
    return st;
  }
  if (!finished) return st;
  try {
    st.status = parseJsonFile(folder / "status.json", "the subject status");
    st.results = parseJsonFile(folder / "results.json", "the subject results");
    st.state = "ok";
  } catch (const InvalidInput& e) {
    st.state = "failed";
    st.error = std::string("cannot read the finished subject: ") + e.what();
  }
  return st;
}

// Thresholds in column order: the cohort's, then any other a subject used, in order of appearance.
std::vector<double> thresholdColumns(const Cohort& cohort, const std::vector<SubjectState>& states) {
  std::vector<double> t = cohort.thresholds;
  for (const auto& s : states)
    if (s.state == "ok")
      for (const auto& x : s.results["thresholds_mm"]) {
        const double v = x.get<double>();
        if (std::find(t.begin(), t.end(), v) == t.end()) t.push_back(v);
      }
  return t;
}

std::vector<Row> rowsOf(const SubjectState& s) {
  std::vector<Row> rows;
  for (const auto& e : s.results["results"]) {
    Row r;
    r.subject = s.id;
    r.position = e["position"].get<std::string>();
    r.a = e["pair"][0].get<std::string>();
    r.b = e["pair"][1].get<std::string>();
    if (e["min_distance_mm"].is_number()) r.values["min_distance_mm"] = e["min_distance_mm"].get<double>();
    r.values["interpenetrating"] = e["interpenetrating"].get<bool>() ? 1.0 : 0.0;
    for (const auto& c : e["contacts"]) {
      const std::string T = thresholdLabel(c["threshold_mm"].get<double>());
      r.values["area_" + T + "_mm2"] = c["area_mm2"].get<double>();
      if (c["centroid"].is_array()) {
        const char* axes[] = {"x", "y", "z"};
        for (int k = 0; k < 3; ++k) r.values["centroid_" + T + "_" + axes[k]] = c["centroid"][k].get<double>();
      }
    }
    if (e.contains("threshold_for_target_mm") && e["threshold_for_target_mm"].is_number())
      r.values["threshold_for_target_mm"] = e["threshold_for_target_mm"].get<double>();
    rows.push_back(std::move(r));
  }
  return rows;
}

struct Stat {
  int n = 0;
  double mean = 0, sd = std::nan(""), min = 0, max = 0;
};

// Mean, sample SD (n - 1; undefined for n < 2), min and max, summed in subject order.
Stat statistics(const std::vector<double>& v) {
  Stat s;
  s.n = static_cast<int>(v.size());
  if (v.empty()) return s;
  double sum = 0;
  for (double x : v) sum += x;
  s.mean = sum / s.n;
  if (s.n > 1) {
    double ss = 0;
    for (double x : v) ss += (x - s.mean) * (x - s.mean);
    s.sd = std::sqrt(ss / (s.n - 1));
  }
  s.min = *std::min_element(v.begin(), v.end());
  s.max = *std::max_element(v.begin(), v.end());
  return s;
}

struct SummaryRow {
  std::string position, a, b, measure;
  Stat stat;
};

// Topology of a surface, so that surfaces of one generator and options group together.
std::string topologyKey(const ManifoldSurface& S) {
  std::ostringstream os;
  const SurfaceOptions& o = S.options();
  os << o.levels << ' ' << o.k << ' ' << o.degree << ' ' << o.grid << ' ' << o.blendInner << ' ' << o.blendOuter << ' '
     << S.topology().generator.nVertices() << ':';
  for (const auto& f : S.topology().generator.faces()) {
    for (int v : f) os << v << ',';
    os << ';';
  }
  return hashHex(os.str());
}

}  // namespace

CohortSummary summarizeCohort(const Cohort& cohort, const std::string& dir, const std::vector<SubjectResult>& results,
                              const RunOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  CohortSummary summary;
  const std::size_t n = cohort.subjects.size();
  std::vector<SubjectState> states;
  for (std::size_t i = 0; i < n; ++i) states.push_back(readState(cohort, dir, i, results));
  for (std::size_t i = 0; i < n; ++i) {
    const auto it = std::find_if(results.begin(), results.end(), [&](const SubjectResult& r) { return r.id == states[i].id; });
    SubjectResult r;
    if (it != results.end()) {
      r = *it;
    } else {
      r.id = states[i].id;
      r.folder = subjectFolder(dir, r.id).string();
      r.status = states[i].state == "ok" ? SubjectStatus::Skipped : SubjectStatus::Failed;
      r.error = states[i].state == "not run" ? "not run yet" : states[i].error;
    }
    if (states[i].state == "failed") {
      r.status = SubjectStatus::Failed;
      r.error = states[i].error;
    }
    summary.subjects.push_back(r);
    if (states[i].state == "not run") ++summary.notRun;
    else if (r.status == SubjectStatus::Done) ++summary.done;
    else if (r.status == SubjectStatus::Skipped) ++summary.skipped;
    else ++summary.failed;
  }

  // Per-subject rows and the summary across subjects.
  const std::vector<double> thresholds = thresholdColumns(cohort, states);
  std::vector<std::string> columns{"min_distance_mm", "interpenetrating"};
  for (double t : thresholds) {
    const std::string T = thresholdLabel(t);
    for (const char* c : {"area_", "centroid_"}) {
      if (std::string(c) == "area_") columns.push_back("area_" + T + "_mm2");
      else
        for (const char* ax : {"x", "y", "z"}) columns.push_back("centroid_" + T + "_" + ax);
    }
  }
  bool anyTarget = cohort.targetArea.has_value();
  std::vector<Row> rows;
  for (const auto& s : states)
    if (s.state == "ok") {
      if (s.results.contains("target_area_mm2")) anyTarget = true;
      for (Row& r : rowsOf(s)) rows.push_back(std::move(r));
    }
  if (anyTarget) columns.push_back("threshold_for_target_mm");

  std::ostringstream csv;
  csv << "subject,position,bone_a,bone_b";
  for (const auto& c : columns) csv << ',' << c;
  csv << '\n';
  for (const Row& r : rows) {
    csv << r.subject << ',' << r.position << ',' << r.a << ',' << r.b;
    for (const auto& c : columns) {
      const auto v = r.values.find(c);
      csv << ',';
      if (v != r.values.end()) csv << (c == "interpenetrating" ? std::to_string(static_cast<int>(v->second)) : number(v->second));
    }
    csv << '\n';
  }

  // Summary per (position, pair, measure), keys in order of first appearance.
  std::vector<std::tuple<std::string, std::string, std::string>> keys;
  std::map<std::tuple<std::string, std::string, std::string>, std::map<std::string, std::vector<double>>> values;
  for (const Row& r : rows) {
    const auto key = std::make_tuple(r.position, r.a, r.b);
    if (!values.count(key)) keys.push_back(key);
    auto& m = values[key];
    for (const auto& c : columns) {
      auto& v = m[c];
      const auto x = r.values.find(c);
      if (x != r.values.end()) v.push_back(x->second);
    }
  }
  std::vector<SummaryRow> summaryRows;
  for (const auto& key : keys)
    for (const auto& c : columns) {
      const auto& v = values[key][c];
      if (v.empty()) continue;
      summaryRows.push_back({std::get<0>(key), std::get<1>(key), std::get<2>(key), c, statistics(v)});
    }
  std::ostringstream sum;
  sum << "position,bone_a,bone_b,measure,n,mean,sd,min,max\n";
  for (const auto& s : summaryRows)
    sum << s.position << ',' << s.a << ',' << s.b << ',' << s.measure << ',' << s.stat.n << ',' << number(s.stat.mean)
        << ',' << number(s.stat.sd) << ',' << number(s.stat.min) << ',' << number(s.stat.max) << '\n';

  // Shape statistics per bone type: the smooth bones of the finished subjects (reference position),
  // grouped by topology (generator and surface options); the largest group with >= 3 subjects.
  Json shapeJson = Json::array();
  struct ShapeInput {
    std::string type;
    std::vector<std::string> ids;
    std::vector<ManifoldSurface> surfaces;
    std::string note;
  };
  std::vector<ShapeInput> shapeInputs;
  if (cohort.shapeStatistics) {
    std::vector<std::string> types;
    std::map<std::string, std::vector<std::pair<std::string, std::string>>> members;  // type -> (id, file)
    for (const auto& s : states) {
      if (s.state != "ok") continue;
      for (const auto& b : s.status["bones"]) {
        if (!b.value("smooth", false)) continue;
        const std::string type = b["type"].get<std::string>();
        if (!members.count(type)) types.push_back(type);
        members[type].emplace_back(s.id, (subjectFolder(dir, s.id) / (b["name"].get<std::string>() + ".surface")).string());
      }
    }
    for (const std::string& type : types) {
      ShapeInput in;
      in.type = type;
      std::map<std::string, std::vector<std::size_t>> groups;
      std::vector<std::string> groupOrder;
      std::vector<ManifoldSurface> all;
      std::vector<std::string> allIds;
      for (const auto& [id, file] : members[type]) {
        try {
          all.push_back(readSurface(file));
        } catch (const InvalidInput& e) {
          summary.notes.push_back("shape " + type + ": subject " + id + " left out: " + e.what());
          continue;
        }
        allIds.push_back(id);
        const std::string key = topologyKey(all.back());
        if (!groups.count(key)) groupOrder.push_back(key);
        groups[key].push_back(all.size() - 1);
      }
      std::string best;
      for (const auto& key : groupOrder)
        if (best.empty() || groups[key].size() > groups[best].size()) best = key;
      if (!best.empty()) {
        for (std::size_t k : groups[best]) {
          in.ids.push_back(allIds[k]);
          in.surfaces.push_back(all[k]);
        }
        if (groupOrder.size() > 1)
          summary.notes.push_back("shape " + type + ": " + std::to_string(all.size() - in.ids.size()) +
                                  " subjects left out: their surfaces have another generator or options than the " +
                                  std::to_string(in.ids.size()) + " used");
      }
      if (in.ids.size() < 3) {
        in.note = "skipped: " + std::to_string(in.ids.size()) +
                  " subjects share a generator; shape statistics need at least 3";
        summary.notes.push_back("shape " + type + ": " + in.note);
      }
      shapeInputs.push_back(std::move(in));
    }
  }

  std::error_code ec;
  const fs::path root(dir);
  fs::create_directories(root, ec);
  if (ec) CARPUS_THROW_INPUT(dir, ": cannot create the folder: ", ec.message());
  fs::remove_all(root / "shape", ec);
  for (ShapeInput& in : shapeInputs) {
    Json sj{{"type", in.type}, {"subjects", in.ids}};
    if (!in.note.empty()) {
      sj["note"] = in.note;
      shapeJson.push_back(sj);
      continue;
    }
    try {
      std::vector<const ManifoldSurface*> ptrs;
      for (const auto& S : in.surfaces) ptrs.push_back(&S);
      analysis::ShapeStatisticsOptions so;
      so.threads = options.threads;
      const analysis::ShapeModel model = analysis::buildShapeModel(in.ids, ptrs, so);
      analysis::ShapeReportOptions sro;
      sro.pictures = options.pictures;
      const fs::path folder = root / "shape" / in.type;
      std::vector<std::string> files;
      for (const std::string& f : analysis::writeShapeReport(folder.string(), model, ptrs, sro)) {
        const std::string rel = fs::path(f).lexically_relative(root).string();
        files.push_back(rel);
        summary.files.push_back(rel);
      }
      Json modes = Json::array();
      for (Eigen::Index m = 0; m < model.variance.size(); ++m)
        modes.push_back({{"variance_mm2", model.variance[m]}, {"sd_mm", std::sqrt(model.variance[m])},
                         {"explained", model.explained[m]}, {"cumulative", model.cumulative[m]}});
      sj["modes"] = modes;
      sj["files"] = files;
      summary.shapeTypes.push_back(in.type);
    } catch (const InvalidInput& e) {
      sj["note"] = std::string("failed: ") + e.what();
      summary.notes.push_back("shape " + in.type + ": " + e.what());
    }
    shapeJson.push_back(sj);
  }

  // cohort.json: statuses (as the folder says: "ok" for finished, whether this run did it or an
  // earlier one), the tables, the shape models, notes. No timings.
  Json cj;
  cj["format"] = "carpus-cohort-results";
  cj["version"] = 1;
  Json subjects = Json::array();
  int ok = 0, failedCount = 0, notRun = 0;
  for (const auto& s : states) {
    Json e{{"id", s.id}, {"status", s.state}};
    if (s.state == "failed") e["error"] = s.error;
    if (s.state == "ok") {
      e["positions"] = s.results["positions"];
      e["pairs"] = s.results["pairs"];
      e["warnings"] = s.status.value("warnings", Json::array());
      ++ok;
    } else if (s.state == "failed") {
      ++failedCount;
    } else {
      ++notRun;
    }
    subjects.push_back(e);
  }
  cj["counts"] = {{"subjects", n}, {"ok", ok}, {"failed", failedCount}, {"not_run", notRun}};
  cj["subjects"] = subjects;
  Json thr = Json::array();
  for (double t : thresholds) thr.push_back(t);
  cj["thresholds_mm"] = thr;
  Json rowsJson = Json::array();
  for (const Row& r : rows) {
    Json e{{"subject", r.subject}, {"position", r.position}, {"pair", {r.a, r.b}}};
    for (const auto& c : columns) {
      const auto v = r.values.find(c);
      e[c] = v == r.values.end() ? Json(nullptr) : Json(v->second);
    }
    rowsJson.push_back(e);
  }
  cj["results"] = rowsJson;
  Json sumJson = Json::array();
  for (const auto& s : summaryRows)
    sumJson.push_back({{"position", s.position}, {"pair", {s.a, s.b}}, {"measure", s.measure}, {"n", s.stat.n},
                       {"mean", s.stat.mean}, {"sd", std::isfinite(s.stat.sd) ? Json(s.stat.sd) : Json(nullptr)},
                       {"min", s.stat.min}, {"max", s.stat.max}});
  cj["summary"] = sumJson;
  cj["shape"] = shapeJson;
  cj["notes"] = summary.notes;

  // report.html
  std::ostringstream html;
  html << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>carpus cohort</title>\n"
       << "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin:1em 0}"
       << "td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}th{background:#eee}"
       << "td.l{text-align:left}img{width:320px;margin:2px}</style></head><body>\n"
       << "<h1>carpus cohort</h1>\n<p>" << n << " subjects: " << ok << " finished, " << failedCount << " failed, "
       << notRun << " not run. Tables: <a href=\"cohort_results.csv\">cohort_results.csv</a> (per subject, "
       << "position and pair), <a href=\"cohort_summary.csv\">cohort_summary.csv</a> (across subjects), "
       << "<a href=\"cohort.json\">cohort.json</a>.</p>\n";
  if (failedCount > 0) {
    html << "<h2>Failed subjects</h2><table><tr><th>subject</th><th>error</th></tr>\n";
    for (const auto& s : states)
      if (s.state == "failed")
        html << "<tr><td class=\"l\">" << htmlEscape(s.id) << "</td><td class=\"l\">" << htmlEscape(s.error) << "</td></tr>\n";
    html << "</table>\n";
  }
  html << "<h2>Joint space across subjects</h2><table><tr><th>position</th><th>pair</th><th>measure</th><th>n</th>"
       << "<th>mean</th><th>SD</th><th>min</th><th>max</th></tr>\n";
  for (const auto& s : summaryRows) {
    if (s.measure.rfind("centroid_", 0) == 0) continue;  // in the CSV
    html << "<tr><td class=\"l\">" << htmlEscape(s.position) << "</td><td class=\"l\">" << htmlEscape(s.a) << "&ndash;"
         << htmlEscape(s.b) << "</td><td class=\"l\">" << htmlEscape(s.measure) << "</td><td>" << s.stat.n << "</td><td>"
         << fixed(s.stat.mean, 3) << "</td><td>" << fixed(s.stat.sd, 3) << "</td><td>" << fixed(s.stat.min, 3)
         << "</td><td>" << fixed(s.stat.max, 3) << "</td></tr>\n";
  }
  html << "</table>\n";
  if (!shapeJson.empty()) {
    html << "<h2>Shape statistics per bone type</h2>\n";
    for (const auto& sj : shapeJson) {
      html << "<h3>" << htmlEscape(sj["type"].get<std::string>()) << "</h3><p>" << sj["subjects"].size() << " subjects";
      if (sj.contains("note")) html << ": " << htmlEscape(sj["note"].get<std::string>());
      html << "</p>\n";
      if (!sj.contains("modes")) continue;
      html << "<table><tr><th>mode</th><th>SD mm</th><th>explained</th><th>cumulative</th></tr>\n";
      int m = 1;
      for (const auto& mode : sj["modes"])
        html << "<tr><td>" << m++ << "</td><td>" << fixed(mode["sd_mm"].get<double>(), 3) << "</td><td>"
             << fixed(mode["explained"].get<double>(), 3) << "</td><td>" << fixed(mode["cumulative"].get<double>(), 3)
             << "</td></tr>\n";
      html << "</table><div>";
      for (const auto& f : sj["files"]) {
        const std::string file = f.get<std::string>();
        if (fs::path(file).extension() == ".png")
          html << "<img src=\"" << htmlEscape(file) << "\" alt=\"" << htmlEscape(file) << "\">";
      }
      html << "</div>\n";
    }
  }
  if (!summary.notes.empty()) {
    html << "<h2>Notes</h2><ul>\n";
    for (const auto& note : summary.notes) html << "<li>" << htmlEscape(note) << "</li>\n";
    html << "</ul>\n";
  }
  html << "</body></html>\n";

  writeFileAtomically((root / "cohort_results.csv").string(), [&](std::ostream& os) { os << csv.str(); });
  writeFileAtomically((root / "cohort_summary.csv").string(), [&](std::ostream& os) { os << sum.str(); });
  writeFileAtomically((root / "cohort.json").string(), [&](std::ostream& os) { os << cj.dump(2) << '\n'; });
  writeFileAtomically((root / "report.html").string(), [&](std::ostream& os) { os << html.str(); });
  for (const char* f : {"cohort_results.csv", "cohort_summary.csv", "cohort.json", "report.html"})
    summary.files.emplace_back(f);
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary;
}

CohortSummary runCohort(const Cohort& cohort, const std::string& dir, const RunOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  std::error_code ec;
  fs::create_directories(subjectsFolder(dir), ec);
  if (ec) CARPUS_THROW_INPUT(dir, ": cannot create the output folder: ", ec.message());
  const int n = static_cast<int>(cohort.subjects.size());
  std::vector<SubjectResult> results(static_cast<std::size_t>(n));
  std::mutex mutex;
  int finished = 0;
  RunOptions inner = options;
  inner.progress = [&](const std::string& line) {
    std::lock_guard<std::mutex> lock(mutex);
    ++finished;
    if (options.progress) options.progress("[" + std::to_string(finished) + "/" + std::to_string(n) + "] " + line);
  };
  tbb::task_arena arena(options.threads > 0 ? options.threads : tbb::task_arena::automatic);
  arena.execute([&] {
    tbb::parallel_for(
        tbb::blocked_range<int>(0, n, 1),
        [&](const tbb::blocked_range<int>& range) {
          for (int i = range.begin(); i < range.end(); ++i) results[i] = runSubject(cohort, i, dir, inner);
        },
        tbb::simple_partitioner());
  });
  CohortSummary summary = summarizeCohort(cohort, dir, results, options);
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary;
}

}  // namespace carpus::cohort

// Reading cohort descriptions (JSON and CSV; layouts in docs/cohort.md) and the small helpers of
// cohort_internal.h. Every error names the file and the place (JSON path, or line and column).
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <set>
#include <sstream>

#include "carpus/cohort/cohort.h"
#include "carpus/surface/error.h"
#include "cohort_internal.h"

namespace carpus::cohort {

namespace detail {

std::string readText(const std::string& path, const std::string& what) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) CARPUS_THROW_INPUT(path, ": cannot open ", what, ": it is a folder");
  std::ifstream in(path, std::ios::binary);
  if (!in) CARPUS_THROW_INPUT(path, ": cannot open ", what, " (missing or unreadable)");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) CARPUS_THROW_INPUT(path, ": cannot read ", what);
  return ss.str();
}

std::string hashHex(const std::string& bytes) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  std::ostringstream os;
  os << std::hex << std::setw(16) << std::setfill('0') << h;
  return os.str();
}

bool isSafeName(const std::string& name) {
  if (name.empty() || name == "." || name == "..") return false;
  return std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' || c == '_' ||
           c == '-';
  });
}

std::string number(double x) {
  if (!std::isfinite(x)) return "";
  return nlohmann::json(x).dump();
}

std::string thresholdLabel(double t) {
  std::ostringstream os;
  os << std::setprecision(10) << t;
  return os.str();
}

}  // namespace detail

namespace {

using Json = nlohmann::ordered_json;
using detail::fs::path;

struct Ctx {
  std::string source;
  std::string baseDir;
  [[noreturn]] void fail(const std::string& where, const std::string& what) const {
    CARPUS_THROW_INPUT(source, ": ", where, ": ", what);
  }
  std::string file(const std::string& where, const std::string& value) const {
    if (value.empty()) fail(where, "expected a non-empty file name");
    path p(value);
    if (p.is_relative()) p = path(baseDir) / p;
    return detail::fs::absolute(p).lexically_normal().string();
  }
  std::string file(const std::string& where, const Json& v) const {
    if (!v.is_string()) fail(where, "expected a file name string");
    return file(where, v.get<std::string>());
  }
  double number(const std::string& where, const Json& v) const {
    if (!v.is_number()) fail(where, "expected a number");
    const double x = v.get<double>();
    if (!std::isfinite(x)) fail(where, "expected a finite number");
    return x;
  }
  int integer(const std::string& where, const Json& v, int lo, int hi) const {
    const double x = number(where, v);
    if (x != std::floor(x) || x < lo || x > hi)
      fail(where, "expected an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    return static_cast<int>(x);
  }
};

// Checks shared by both layouts, once every subject is read. `places[i]` names subject i in messages.
void checkCohort(const Ctx& c, Cohort& cohort, const std::vector<std::string>& places) {
  if (cohort.subjects.empty()) c.fail("subjects", "no subjects");
  std::set<std::string> ids;
  std::set<std::string> boneNames;
  bool anyRaw = false;
  for (std::size_t i = 0; i < cohort.subjects.size(); ++i) {
    SubjectInput& s = cohort.subjects[i];
    const std::string& at = places[i];
    if (!detail::isSafeName(s.id))
      c.fail(at + ".id", "subject id '" + s.id + "' must be letters, digits, '.', '_' or '-' (it names the output folder)");
    if (!ids.insert(s.id).second) c.fail(at + ".id", "subject id '" + s.id + "' appears twice");
    if (!s.scene.empty()) {
      if (!s.bones.empty() || !s.positions.empty())
        c.fail(at, "give either \"scene\" or \"bones\" and \"positions\", not both");
      continue;
    }
    anyRaw = true;
    if (s.bones.empty()) c.fail(at + ".bones", "no bones (give \"scene\", or \"bones\" and \"positions\")");
    if (s.positions.empty()) c.fail(at + ".positions", "no positions");
    std::set<std::string> names, positions;
    for (BoneInput& b : s.bones) {
      const std::string where = at + ".bones." + b.name;
      if (!detail::isSafeName(b.name))
        c.fail(where, "bone name '" + b.name + "' must be letters, digits, '.', '_' or '-' (it names files)");
      if (!names.insert(b.name).second) c.fail(where, "bone '" + b.name + "' appears twice");
      const int inputs = !b.surface.empty() + !b.mesh.empty() + !b.points.empty();
      if (inputs != 1)
        c.fail(where, "give exactly one of \"surface\", \"mesh\" and \"points\" (found " + std::to_string(inputs) + ")");
      if (b.type.empty()) b.type = b.name;
      if (!detail::isSafeName(b.type))
        c.fail(where + ".type", "bone type '" + b.type + "' must be letters, digits, '.', '_' or '-' (it names a folder)");
      if (!b.generator.empty() && b.points.empty()) c.fail(where + ".generator", "a generator only goes with \"points\"");
      if (!b.points.empty() && b.generator.empty()) {
        const auto it = std::find_if(cohort.generators.begin(), cohort.generators.end(),
                                     [&](const auto& g) { return g.first == b.type; });
        if (it == cohort.generators.end())
          c.fail(where, "points need a generator: give \"generator\" here or \"generators\": {\"" + b.type +
                            "\": FILE} for the cohort");
        b.generator = it->second;
      }
      boneNames.insert(b.name);
    }
    for (const auto& [name, file] : s.positions) {
      (void)file;
      if (name.empty()) c.fail(at + ".positions", "empty position name");
      if (!positions.insert(name).second) c.fail(at + ".positions." + name, "position '" + name + "' appears twice");
    }
  }
  for (std::size_t k = 0; k < cohort.pairs.size(); ++k) {
    const auto& [a, b] = cohort.pairs[k];
    const std::string where = "pairs[" + std::to_string(k) + "]";
    if (a == b) c.fail(where, "bone '" + a + "' paired with itself");
    for (const std::string& n : {a, b})
      if (anyRaw && !boneNames.count(n)) {
        std::string known;
        for (const auto& x : boneNames) known += (known.empty() ? "" : ", ") + x;
        c.fail(where, "bone '" + n + "' is no subject's bone; bones: " + known);
      }
  }
  if (!cohort.autoPairs && cohort.pairs.empty()) c.fail("pairs", "no pairs (give pairs or \"auto\")");
  if (!(cohort.maxDistance > 0)) c.fail("max_distance_mm", "must be > 0");
  if (cohort.thresholds.empty()) c.fail("thresholds_mm", "expected at least one threshold");
  for (std::size_t k = 0; k < cohort.thresholds.size(); ++k)
    if (!(cohort.thresholds[k] > 0 && cohort.thresholds[k] < cohort.maxDistance))
      c.fail("thresholds_mm[" + std::to_string(k) + "]",
             "threshold " + detail::thresholdLabel(cohort.thresholds[k]) + " mm must be in (0, max_distance_mm " +
                 detail::thresholdLabel(cohort.maxDistance) + ")");
  if (cohort.targetArea && !(*cohort.targetArea > 0)) c.fail("target_area_mm2", "must be > 0");
  if (cohort.targetArea && cohort.maxDistance <= 3.0)
    c.fail("target_area_mm2", "a target area needs max_distance_mm above the 3 mm search interval");
  if (!(cohort.autoPairDistance > 0 && cohort.autoPairDistance <= cohort.maxDistance))
    c.fail("auto_pair_distance_mm", "must be in (0, max_distance_mm]");
}

Cohort parseCsv(const std::string& text, const std::string& source, const std::string& baseDir) {
  Ctx c{source, baseDir};
  Cohort cohort;
  cohort.source = source;
  std::istringstream in(text);
  std::string line;
  int lineNo = 0;
  std::vector<std::string> header;
  int headerLine = 0;
  std::vector<std::string> places;
  auto split = [](const std::string& l) {
    std::vector<std::string> cells;
    std::string cell;
    std::istringstream ls(l);
    while (std::getline(ls, cell, ',')) {
      const auto b = cell.find_first_not_of(" \t"), e = cell.find_last_not_of(" \t");
      cells.push_back(b == std::string::npos ? std::string() : cell.substr(b, e - b + 1));
    }
    if (!l.empty() && l.back() == ',') cells.emplace_back();
    return cells;
  };
  const std::string expected =
      "expected the first column 'subject', then 'scene' or columns points:<bone>, mesh:<bone>, surface:<bone>, "
      "generator:<bone>, type:<bone>, position:<name>";
  while (std::getline(in, line)) {
    ++lineNo;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const auto first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    const std::vector<std::string> cells = split(line);
    const std::string at = "line " + std::to_string(lineNo);
    if (header.empty()) {
      header = cells;
      headerLine = lineNo;
      if (header[0] != "subject") c.fail(at, "header starts with '" + header[0] + "'; " + expected);
      std::set<std::string> seen;
      for (std::size_t k = 1; k < header.size(); ++k) {
        const std::string& h = header[k];
        const std::string col = at + ", column " + std::to_string(k + 1);
        if (!seen.insert(h).second) c.fail(col, "column '" + h + "' appears twice");
        if (h == "scene") continue;
        const auto colon = h.find(':');
        const std::string kind = colon == std::string::npos ? h : h.substr(0, colon);
        const std::string name = colon == std::string::npos ? "" : h.substr(colon + 1);
        static const std::set<std::string> kinds{"points", "mesh", "surface", "generator", "type", "position"};
        if (!kinds.count(kind) || name.empty()) c.fail(col, "unknown column '" + h + "'; " + expected);
      }
      continue;
    }
    if (cells.size() != header.size())
      c.fail(at, "has " + std::to_string(cells.size()) + " fields; the header (line " + std::to_string(headerLine) +
                     ") has " + std::to_string(header.size()));
    SubjectInput s;
    s.id = cells[0];
    const std::string place = at + " (subject '" + s.id + "')";
    for (std::size_t k = 1; k < header.size(); ++k) {
      const std::string& h = header[k];
      const std::string& v = cells[k];
      const std::string where = place + ", column " + h;
      if (h == "scene") {
        if (!v.empty()) s.scene = c.file(where, v);
        continue;
      }
      const auto colon = h.find(':');
      const std::string kind = h.substr(0, colon), name = h.substr(colon + 1);
      if (kind == "position") {
        s.positions.emplace_back(name, v.empty() ? std::string() : c.file(where, v));
        continue;
      }
      if (v.empty()) continue;
      auto bone = std::find_if(s.bones.begin(), s.bones.end(), [&](const BoneInput& b) { return b.name == name; });
      if (bone == s.bones.end()) {
        s.bones.push_back(BoneInput{name, "", "", "", "", ""});
        bone = s.bones.end() - 1;
      }
      if (kind == "type") bone->type = v;
      else if (kind == "points") bone->points = c.file(where, v);
      else if (kind == "mesh") bone->mesh = c.file(where, v);
      else if (kind == "surface") bone->surface = c.file(where, v);
      else bone->generator = c.file(where, v);
    }
    if (!s.scene.empty()) {  // position columns of a scene row must be empty
      const bool anyPosition = std::any_of(s.positions.begin(), s.positions.end(),
                                           [](const auto& p) { return !p.second.empty(); });
      if (!anyPosition) s.positions.clear();
    }
    // A bone row with only a type/generator cell has no input: reported by checkCohort.
    cohort.subjects.push_back(std::move(s));
    places.push_back(place);
  }
  if (header.empty()) c.fail("line 1", "empty file; " + expected);
  checkCohort(c, cohort, places);
  return cohort;
}

std::vector<std::pair<std::string, std::string>> parsePairs(const Ctx& c, const Json& v, bool& autoPairs) {
  std::vector<std::pair<std::string, std::string>> pairs;
  if (v.is_string()) {
    if (v != "auto") c.fail("pairs", "expected \"auto\" or an array of [\"a\", \"b\"] pairs");
    autoPairs = true;
    return pairs;
  }
  if (!v.is_array() || v.empty()) c.fail("pairs", "expected \"auto\" or a non-empty array of [\"a\", \"b\"] pairs");
  autoPairs = false;
  for (std::size_t i = 0; i < v.size(); ++i) {
    const Json& q = v[i];
    if (!q.is_array() || q.size() != 2 || !q[0].is_string() || !q[1].is_string())
      c.fail("pairs[" + std::to_string(i) + "]", "expected a pair of bone names [\"a\", \"b\"]");
    pairs.emplace_back(q[0].get<std::string>(), q[1].get<std::string>());
  }
  return pairs;
}

}  // namespace

Cohort parseCohortJson(const std::string& text, const std::string& source, const std::string& baseDir) {
  Ctx c{source, baseDir};
  Json j;
  try {
    j = Json::parse(text);
  } catch (const Json::parse_error& e) {
    CARPUS_THROW_INPUT(source, ": invalid JSON at byte ", e.byte, ": ", e.what());
  } catch (const Json::exception& e) {
    CARPUS_THROW_INPUT(source, ": invalid JSON: ", e.what());
  }
  if (!j.is_object()) c.fail("top level", "expected a JSON object {\"subjects\": [...], ...}");
  static const std::vector<std::string> known{"subjects", "pairs", "thresholds_mm", "generators", "target_area_mm2",
                                              "max_distance_mm", "auto_pair_distance_mm", "resolution", "fit_levels",
                                              "shape_statistics", "format", "version"};
  std::string knownList;
  for (const auto& k : known) knownList += (knownList.empty() ? "" : ", ") + k;
  for (const auto& [k, v] : j.items())
    if (std::find(known.begin(), known.end(), k) == known.end()) c.fail("key '" + k + "'", "unknown key (known: " + knownList + ")");
  if (j.contains("format") && j["format"] != "carpus-cohort") c.fail("format", "expected \"carpus-cohort\"");
  if (j.contains("version") && j["version"] != 1) c.fail("version", "expected 1");

  Cohort cohort;
  cohort.source = source;
  if (j.contains("pairs")) cohort.pairs = parsePairs(c, j["pairs"], cohort.autoPairs);
  if (j.contains("thresholds_mm")) {
    const Json& t = j["thresholds_mm"];
    if (!t.is_array() || t.empty()) c.fail("thresholds_mm", "expected a non-empty array of numbers");
    cohort.thresholds.clear();
    for (std::size_t i = 0; i < t.size(); ++i)
      cohort.thresholds.push_back(c.number("thresholds_mm[" + std::to_string(i) + "]", t[i]));
  }
  if (j.contains("target_area_mm2")) cohort.targetArea = c.number("target_area_mm2", j["target_area_mm2"]);
  if (j.contains("max_distance_mm")) cohort.maxDistance = c.number("max_distance_mm", j["max_distance_mm"]);
  if (j.contains("auto_pair_distance_mm"))
    cohort.autoPairDistance = c.number("auto_pair_distance_mm", j["auto_pair_distance_mm"]);
  if (j.contains("resolution")) cohort.resolution = c.integer("resolution", j["resolution"], 1, 64);
  if (j.contains("fit_levels")) cohort.fitLevels = c.integer("fit_levels", j["fit_levels"], 1, 3);
  if (j.contains("shape_statistics")) {
    if (!j["shape_statistics"].is_boolean()) c.fail("shape_statistics", "expected true or false");
    cohort.shapeStatistics = j["shape_statistics"].get<bool>();
  }
  if (j.contains("generators")) {
    const Json& g = j["generators"];
    if (!g.is_object()) c.fail("generators", "expected an object bone type -> generator file");
    for (const auto& [type, file] : g.items()) cohort.generators.emplace_back(type, c.file("generators." + type, file));
  }

  if (!j.contains("subjects") || !j["subjects"].is_array() || j["subjects"].empty())
    c.fail("subjects", "expected a non-empty array of subjects, e.g. [{\"id\": \"s01\", \"scene\": \"s01.json\"}]");
  std::vector<std::string> places;
  const Json& subjects = j["subjects"];
  for (std::size_t i = 0; i < subjects.size(); ++i) {
    std::string at = "subjects[" + std::to_string(i) + "]";
    const Json& sj = subjects[i];
    if (!sj.is_object()) c.fail(at, "expected an object {\"id\": ..., \"scene\": ...} or {\"id\", \"bones\", \"positions\"}");
    if (!sj.contains("id") || !sj["id"].is_string()) c.fail(at + ".id", "expected a subject id string");
    SubjectInput s;
    s.id = sj["id"].get<std::string>();
    at += " ('" + s.id + "')";
    for (const auto& [k, v] : sj.items())
      if (k != "id" && k != "scene" && k != "bones" && k != "positions")
        c.fail(at + "." + k, "unknown key (known: id, scene, bones, positions)");
    if (sj.contains("scene") && (sj.contains("bones") || sj.contains("positions")))
      c.fail(at, "give either \"scene\" or \"bones\" and \"positions\", not both");
    if (sj.contains("scene")) s.scene = c.file(at + ".scene", sj["scene"]);
    if (sj.contains("bones")) {
      const Json& bj = sj["bones"];
      if (!bj.is_object()) c.fail(at + ".bones", "expected an object bone name -> {\"points\"|\"mesh\"|\"surface\": FILE}");
      for (const auto& [name, b] : bj.items()) {
        const std::string where = at + ".bones." + name;
        if (!b.is_object()) c.fail(where, "expected an object {\"points\"|\"mesh\"|\"surface\": FILE, ...}");
        BoneInput in{name, "", "", "", "", ""};
        for (const auto& [k, v] : b.items()) {
          if (k == "points") in.points = c.file(where + ".points", v);
          else if (k == "mesh") in.mesh = c.file(where + ".mesh", v);
          else if (k == "surface") in.surface = c.file(where + ".surface", v);
          else if (k == "generator") in.generator = c.file(where + ".generator", v);
          else if (k == "type") {
            if (!v.is_string()) c.fail(where + ".type", "expected a bone type string");
            in.type = v.get<std::string>();
          } else {
            c.fail(where + "." + k, "unknown key (known: points, mesh, surface, generator, type)");
          }
        }
        s.bones.push_back(std::move(in));
      }
    }
    if (sj.contains("positions")) {
      const Json& pj = sj["positions"];
      if (!pj.is_object()) c.fail(at + ".positions", "expected an object position -> Motion or pose file (\"\": reference)");
      for (const auto& [name, f] : pj.items()) {
        const std::string where = at + ".positions." + name;
        if (!f.is_string()) c.fail(where, "expected a file name string (\"\" for the reference position)");
        const std::string v = f.get<std::string>();
        s.positions.emplace_back(name, v.empty() ? std::string() : c.file(where, v));
      }
    }
    cohort.subjects.push_back(std::move(s));
    places.push_back(at);
  }
  checkCohort(c, cohort, places);
  return cohort;
}

Cohort readCohort(const std::string& file) {
  const std::string text = detail::readText(file, "the cohort file");
  const std::string base = detail::fs::absolute(detail::fs::path(file)).parent_path().string();
  std::string ext = detail::fs::path(file).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  if (ext == ".csv") return parseCsv(text, file, base);
  if (ext == ".json") return parseCohortJson(text, file, base);
  CARPUS_THROW_INPUT(file, ": unknown cohort file type '", ext, "'; expected .json or .csv");
}

}  // namespace carpus::cohort

#include "carpus/analysis/scene.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "carpus/kinematics/pose_io.h"
#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/surface_io.h"

namespace carpus::analysis {

using kinematics::RigidTransform;
using Json = nlohmann::ordered_json;

namespace {

std::string joinNames(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "" : ", ") + n;
  return s;
}

struct Ctx {
  std::string source;
  std::string baseDir;
  [[noreturn]] void fail(const std::string& where, const std::string& what) const {
    CARPUS_THROW_INPUT(source, ": ", where, ": ", what);
  }
  std::string path(const std::string& where, const Json& v) const {
    if (!v.is_string() || v.get<std::string>().empty()) fail(where, "expected a non-empty file name string");
    std::filesystem::path p(v.get<std::string>());
    if (p.is_relative() && !baseDir.empty()) p = std::filesystem::path(baseDir) / p;
    return p.lexically_normal().string();
  }
  double number(const std::string& where, const Json& v) const {
    if (!v.is_number()) fail(where, "expected a number");
    const double x = v.get<double>();
    if (!std::isfinite(x)) fail(where, "expected a finite number");
    return x;
  }
};

RigidTransform parseMatrix(const Ctx& c, const std::string& where, const Json& v) {
  Eigen::Matrix4d M;
  if (v.is_array() && v.size() == 4 && v[0].is_array()) {
    for (int r = 0; r < 4; ++r) {
      if (!v[r].is_array() || v[r].size() != 4) c.fail(where, "row " + std::to_string(r + 1) + " must hold 4 numbers");
      for (int k = 0; k < 4; ++k) M(r, k) = c.number(where + "[" + std::to_string(r) + "][" + std::to_string(k) + "]", v[r][k]);
    }
  } else if (v.is_array() && v.size() == 16) {
    for (int i = 0; i < 16; ++i) M(i / 4, i % 4) = c.number(where + "[" + std::to_string(i) + "]", v[i]);
  } else {
    c.fail(where, "expected a 4x4 matrix: 4 rows of 4 numbers (row-major), or 16 numbers");
  }
  return RigidTransform::fromMatrix4(M, c.source + ": " + where);
}

}  // namespace

int Scene::boneIndex(const std::string& name) const {
  for (std::size_t i = 0; i < bones.size(); ++i)
    if (bones[i].name() == name) return static_cast<int>(i);
  std::vector<std::string> names;
  for (const Bone& b : bones) names.push_back(b.name());
  CARPUS_THROW_INPUT("unknown bone '", name, "'; known bones: ", joinNames(names));
}

int Scene::positionIndex(const std::string& name) const {
  const auto it = std::find(positions.begin(), positions.end(), name);
  if (it == positions.end()) CARPUS_THROW_INPUT("unknown position '", name, "'; known positions: ", joinNames(positions));
  return static_cast<int>(it - positions.begin());
}

void Scene::validate() const {
  if (bones.empty()) CARPUS_THROW_INPUT("scene: no bones");
  if (positions.empty()) CARPUS_THROW_INPUT("scene: no positions");
  std::set<std::string> names;
  for (const Bone& b : bones)
    if (!names.insert(b.name()).second) CARPUS_THROW_INPUT("scene: bone name '", b.name(), "' appears twice");
  if (poses.size() != positions.size())
    CARPUS_THROW_INPUT("scene: ", poses.size(), " pose lists for ", positions.size(), " positions");
  for (std::size_t p = 0; p < poses.size(); ++p)
    if (poses[p].size() != bones.size())
      CARPUS_THROW_INPUT("scene: position '", positions[p], "' has ", poses[p].size(), " poses for ", bones.size(), " bones");
  const int nb = static_cast<int>(bones.size());
  for (const auto& [a, b] : pairs) {
    if (a < 0 || a >= nb || b < 0 || b >= nb) CARPUS_THROW_INPUT("scene: pair (", a, ", ", b, ") has a bone index out of range");
    if (a == b) CARPUS_THROW_INPUT("scene: pair of bone '", bones[a].name(), "' with itself");
  }
  if (pairs.empty() && !autoPairs) CARPUS_THROW_INPUT("scene: no bone pairs (give \"pairs\" or \"auto\")");
  if (!(maxDistance > 0)) CARPUS_THROW_INPUT("scene: max distance must be > 0 mm, got ", maxDistance);
  if (thresholds.empty()) CARPUS_THROW_INPUT("scene: no contact thresholds");
  for (double t : thresholds)
    if (!(t > 0) || !(t < maxDistance))
      CARPUS_THROW_INPUT("scene: contact threshold ", t, " mm must be in (0, max distance ", maxDistance, " mm)");
  if (targetArea && !(*targetArea > 0)) CARPUS_THROW_INPUT("scene: the target area must be > 0 mm^2");
  if (targetArea && maxDistance <= 3.0)
    CARPUS_THROW_INPUT("scene: a target area needs a max distance above the 3 mm search interval, got ", maxDistance);
  if (!(autoPairDistance > 0) || autoPairDistance > maxDistance)
    CARPUS_THROW_INPUT("scene: the auto-pair distance must be in (0, max distance ", maxDistance, " mm], got ", autoPairDistance);
}

Scene parseScene(const std::string& text, const std::string& source, const std::string& baseDir,
                 const SceneReadOptions& options) {
  Ctx c{source, baseDir};
  Json j;
  try {
    j = Json::parse(text);
  } catch (const Json::parse_error& e) {
    CARPUS_THROW_INPUT(source, ": invalid JSON at byte ", e.byte, ": ", e.what());
  } catch (const Json::exception& e) {  // out_of_range: a number beyond double range, e.g. 1e400
    CARPUS_THROW_INPUT(source, ": invalid JSON: ", e.what());
  }
  if (!j.is_object()) c.fail("top level", "expected a JSON object");
  static const std::set<std::string> known{"bones", "positions", "pairs", "thresholds_mm", "target_area_mm2",
                                           "max_distance_mm", "auto_pair_distance_mm", "resolution", "along_normal",
                                           "format", "version", "units", "reference"};
  for (const auto& [k, v] : j.items())
    if (!known.count(k)) c.fail("key '" + k + "'", "unknown key (known: bones, positions, pairs, thresholds_mm, target_area_mm2, max_distance_mm, auto_pair_distance_mm, resolution, along_normal)");
  if (j.contains("units") && j["units"] != "mm") c.fail("units", "only \"mm\" is supported");

  Scene s;
  BoneOptions bo = options.bone;
  if (j.contains("resolution")) {
    const double r = c.number("resolution", j["resolution"]);
    if (r != std::floor(r) || r < 1 || r > 64) c.fail("resolution", "expected an integer in [1, 64]");
    bo.resolution = static_cast<int>(r);
  }
  if (j.contains("max_distance_mm")) s.maxDistance = c.number("max_distance_mm", j["max_distance_mm"]);
  if (j.contains("auto_pair_distance_mm")) s.autoPairDistance = c.number("auto_pair_distance_mm", j["auto_pair_distance_mm"]);
  if (j.contains("target_area_mm2")) s.targetArea = c.number("target_area_mm2", j["target_area_mm2"]);
  if (j.contains("along_normal")) {
    if (!j["along_normal"].is_boolean()) c.fail("along_normal", "expected true or false");
    s.alongNormal = j["along_normal"].get<bool>();
  }
  if (j.contains("thresholds_mm")) {
    const Json& t = j["thresholds_mm"];
    if (!t.is_array() || t.empty()) c.fail("thresholds_mm", "expected a non-empty array of numbers");
    s.thresholds.clear();
    for (std::size_t i = 0; i < t.size(); ++i) s.thresholds.push_back(c.number("thresholds_mm[" + std::to_string(i) + "]", t[i]));
  }

  // Bones.
  if (!j.contains("bones") || !j["bones"].is_object() || j["bones"].empty())
    c.fail("bones", "expected an object of bones, e.g. {\"lun\": {\"surface\": \"lun.surface\"}}");
  for (const auto& [name, b] : j["bones"].items()) {
    const std::string where = "bones." + name;
    if (!b.is_object()) c.fail(where, "expected {\"surface\": FILE} or {\"mesh\": FILE}");
    for (const auto& [k, v] : b.items())
      if (k != "surface" && k != "mesh") c.fail(where + "." + k, "unknown key (expected \"surface\" or \"mesh\")");
    if (b.contains("surface") == b.contains("mesh")) c.fail(where, "give exactly one of \"surface\" and \"mesh\"");
    if (b.contains("surface")) {
      s.bones.push_back(Bone::fromSurface(name, readSurface(c.path(where + ".surface", b["surface"])), bo));
    } else {
      s.bones.push_back(Bone::fromMesh(name, readMesh(c.path(where + ".mesh", b["mesh"]))));
    }
  }
  std::vector<std::string> boneNames;
  for (const Bone& b : s.bones) boneNames.push_back(b.name());
  auto bone = [&](const std::string& where, const std::string& name) {
    const auto it = std::find(boneNames.begin(), boneNames.end(), name);
    if (it == boneNames.end()) c.fail(where, "unknown bone '" + name + "'; known bones: " + joinNames(boneNames));
    return static_cast<int>(it - boneNames.begin());
  };

  // Positions.
  if (!j.contains("positions") || !j["positions"].is_object() || j["positions"].empty())
    c.fail("positions", "expected an object of positions, e.g. {\"neutral\": {}}");
  for (const auto& [pname, p] : j["positions"].items()) {
    const std::string where = "positions." + pname;
    if (!p.is_object()) c.fail(where, "expected an object ({}, {\"motion\": FILE} or {\"poses\": {...}})");
    for (const auto& [k, v] : p.items())
      if (k != "motion" && k != "poses") c.fail(where + "." + k, "unknown key (expected \"motion\" or \"poses\")");
    std::vector<RigidTransform> poses(s.bones.size());
    if (p.contains("motion")) {
      const std::string file = c.path(where + ".motion", p["motion"]);
      const auto motion = kinematics::readMotionFile(file);
      const auto& order = kinematics::motionFileBones();
      std::vector<std::string> missing;
      for (std::size_t b = 0; b < s.bones.size(); ++b) {
        const auto it = std::find(order.begin(), order.end(), boneNames[b]);
        if (it == order.end()) {
          if (!(p.contains("poses") && p["poses"].contains(boneNames[b]))) missing.push_back(boneNames[b]);
          continue;
        }
        poses[b] = motion[static_cast<std::size_t>(it - order.begin())];
      }
      if (!missing.empty())
        s.warnings.push_back(source + ": " + where + ": the Motion file names no pose for " + joinNames(missing) +
                             " (Motion bones: rad uln sca lun trq pis tpd tpm cap ham mc1..mc5); left at identity");
    }
    if (p.contains("poses")) {
      if (!p["poses"].is_object()) c.fail(where + ".poses", "expected an object bone -> 4x4 matrix");
      for (const auto& [bname, m] : p["poses"].items())
        poses[bone(where + ".poses." + bname, bname)] = parseMatrix(c, where + ".poses." + bname, m);
    }
    s.positions.push_back(pname);
    s.poses.push_back(std::move(poses));
  }

  // Pairs.
  if (!j.contains("pairs")) c.fail("pairs", "missing: give [[\"a\", \"b\"], ...] or \"auto\"");
  const Json& pairs = j["pairs"];
  if (pairs.is_string()) {
    if (pairs != "auto") c.fail("pairs", "expected \"auto\" or an array of [\"a\", \"b\"] pairs");
    s.autoPairs = true;
  } else if (pairs.is_array() && !pairs.empty()) {
    for (std::size_t i = 0; i < pairs.size(); ++i) {
      const std::string where = "pairs[" + std::to_string(i) + "]";
      const Json& q = pairs[i];
      if (!q.is_array() || q.size() != 2 || !q[0].is_string() || !q[1].is_string())
        c.fail(where, "expected a pair of bone names [\"a\", \"b\"]");
      const int a = bone(where, q[0].get<std::string>()), b = bone(where, q[1].get<std::string>());
      if (a == b) c.fail(where, "a bone paired with itself");
      s.pairs.emplace_back(a, b);
    }
  } else {
    c.fail("pairs", "expected \"auto\" or a non-empty array of [\"a\", \"b\"] pairs");
  }
  try {
    s.validate();
  } catch (const InvalidInput& e) {
    CARPUS_THROW_INPUT(source, ": ", e.what());
  }
  return s;
}

Scene readScene(const std::string& path, const SceneReadOptions& options) {
  std::ifstream in(path, std::ios::binary);
  if (!in) CARPUS_THROW_INPUT(path, ": cannot open the scene file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) CARPUS_THROW_INPUT(path, ": cannot read the scene file");
  const std::string base = std::filesystem::path(path).parent_path().string();
  return parseScene(ss.str(), path, base, options);
}

}  // namespace carpus::analysis

// A phantom cohort: phantom wrists whose chosen bones are stretched along their shape frame's x and
// z axes by per-subject scores (two known modes per bone type), CT-style point clouds in the
// reference position, one nominal generator per bone type, Motion files, truth.csv, cohort.json.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include "carpus/cohort/cohort.h"
#include "carpus/fit/wrist_phantom.h"
#include "carpus/kinematics/pose_io.h"
#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/point_cloud_io.h"
#include "cohort_internal.h"

namespace carpus::cohort {

namespace {

using Json = nlohmann::ordered_json;
using namespace detail;

// Motion-file bone names -> phantom wrist bone names.
const std::map<std::string, std::string>& phantomNames() {
  static const std::map<std::string, std::string> names{
      {"rad", "radius"},    {"uln", "ulna"},      {"sca", "scaphoid"}, {"lun", "lunate"}, {"trq", "triquetrum"},
      {"pis", "pisiform"},  {"tpd", "trapezoid"}, {"tpm", "trapezium"}, {"cap", "capitate"}, {"ham", "hamate"},
      {"mc1", "mc1"},       {"mc2", "mc2"},       {"mc3", "mc3"},      {"mc4", "mc4"},     {"mc5", "mc5"}};
  return names;
}

std::uint64_t mix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

std::string subjectId(int i, int n) {
  const int width = std::max(2, static_cast<int>(std::to_string(n).size()));
  std::string s = std::to_string(i + 1);
  return "s" + std::string(static_cast<std::size_t>(width) - s.size(), '0') + s;
}

void makeFolder(const fs::path& folder) {
  std::error_code ec;
  fs::create_directories(folder, ec);
  if (ec || !fs::is_directory(folder, ec)) CARPUS_THROW_INPUT(folder.string(), ": cannot create the folder");
}

}  // namespace

std::string writePhantomCohort(const std::string& dir, const PhantomCohortOptions& o) {
  if (o.subjects < 1 || o.subjects > 10000)
    CARPUS_THROW_INPUT("phantom cohort: subjects is ", o.subjects, "; expected 1..10000");
  if (o.bones.empty()) CARPUS_THROW_INPUT("phantom cohort: no bones");
  if (o.positions.empty()) CARPUS_THROW_INPUT("phantom cohort: no positions");
  if (!(o.modeAmount >= 0 && o.modeAmount <= 0.1))
    CARPUS_THROW_INPUT("phantom cohort: modeAmount is ", o.modeAmount, "; expected [0, 0.1]");
  if (!(o.sliceMm > 0) || !(o.spacingMm > 0) || !(o.noiseMm >= 0))
    CARPUS_THROW_INPUT("phantom cohort: slice and point spacing must be > 0 mm and noise >= 0 mm");
  if (o.fitLevels < 1 || o.fitLevels > 3) CARPUS_THROW_INPUT("phantom cohort: fitLevels is ", o.fitLevels, "; expected 1..3");
  if (o.resolution < 1 || o.resolution > 64)
    CARPUS_THROW_INPUT("phantom cohort: resolution is ", o.resolution, "; expected 1..64");
  std::set<std::string> seen;
  for (const std::string& b : o.bones) {
    if (!phantomNames().count(b)) {
      std::string known;
      for (const auto& n : kinematics::motionFileBones()) known += (known.empty() ? "" : ", ") + n;
      CARPUS_THROW_INPUT("phantom cohort: unknown bone '", b, "'; bones: ", known);
    }
    if (!seen.insert(b).second) CARPUS_THROW_INPUT("phantom cohort: bone '", b, "' appears twice");
  }
  const fit::WristPhantom nominal = fit::makeWristPhantom({});
  std::vector<int> positionIndex;
  for (const std::string& p : o.positions) positionIndex.push_back(nominal.positionIndex(p));  // throws for unknown
  for (int b : o.brokenSubjects)
    if (b < 0 || b >= o.subjects)
      CARPUS_THROW_INPUT("phantom cohort: broken subject ", b, " is out of range [0, ", o.subjects, ")");

  const fs::path root(dir);
  makeFolder(root / "generators");
  makeFolder(root / "motion");

  // Generators: the nominal phantom's, one per bone type, shared by every subject.
  Json generators = Json::object();
  for (const std::string& b : o.bones) {
    const int bi = nominal.boneIndex(phantomNames().at(b));
    const std::string file = "generators/" + b + ".obj";
    writeMesh((root / file).string(), fit::phantomGenerator(nominal.bones[bi].shape));
    generators[b] = file;
  }
  // Motion files: the phantom's motion law does not depend on the shapes, so one per position.
  kinematics::PoseSeries series("neutral");
  for (std::size_t k = 0; k < o.positions.size(); ++k) {
    if (o.positions[k] == "neutral") continue;
    const fit::WristPosition& wp = nominal.positions[positionIndex[k]];
    for (int b = 0; b < nominal.nBones(); ++b) {
      std::string shortName;
      for (const auto& [s, l] : phantomNames())
        if (l == nominal.bones[b].name) shortName = s;
      kinematics::RigidTransform T;
      T.rotation = wp.motion[b].linear();
      T.translation = wp.motion[b].translation();
      series.setPose(shortName, o.positions[k], T);
    }
    kinematics::writeMotionFile((root / "motion" / ("Motion_" + o.positions[k] + ".dat")).string(), series,
                                o.positions[k]);
  }

  // Pairs: the phantom's articulations among the chosen bones ("auto" when there are none).
  Json pairs = Json::array();
  for (const auto& [i, j] : nominal.articulations) {
    std::string a, b;
    for (const auto& [s, l] : phantomNames()) {
      if (l == nominal.bones[i].name) a = s;
      if (l == nominal.bones[j].name) b = s;
    }
    if (std::find(o.bones.begin(), o.bones.end(), a) != o.bones.end() &&
        std::find(o.bones.begin(), o.bones.end(), b) != o.bones.end())
      pairs.push_back({a, b});
  }

  std::ostringstream truth;
  truth << "subject,bone,score_x,score_z,stretch_x,stretch_z\n";
  Json subjects = Json::array();
  for (int s = 0; s < o.subjects; ++s) {
    const std::string id = subjectId(s, o.subjects);
    std::mt19937_64 rng(mix(o.seed * 0x100000001b3ULL + static_cast<std::uint64_t>(s)));
    std::normal_distribution<double> normal(0.0, 1.0);
    fit::WristPhantomOptions wo;
    std::vector<std::pair<double, double>> scores;
    for (const std::string& b : o.bones) {
      const double zx = std::clamp(normal(rng), -2.0, 2.0), zz = std::clamp(normal(rng), -2.0, 2.0);
      scores.emplace_back(zx, zz);
      fit::ShapeVariation v;
      v.proportions = Eigen::Vector3d(1 + o.modeAmount * zx, 1.0, 1 + o.modeAmount * zz);
      wo.boneVariations.emplace_back(phantomNames().at(b), v);
      truth << id << ',' << b << ',' << number(zx) << ',' << number(zz) << ',' << number(1 + o.modeAmount * zx) << ','
            << number(1 + o.modeAmount * zz) << '\n';
    }
    const fit::WristPhantom wrist = fit::makeWristPhantom(wo);
    makeFolder(root / id);
    Json bones = Json::object();
    const bool broken = std::find(o.brokenSubjects.begin(), o.brokenSubjects.end(), s) != o.brokenSubjects.end();
    for (std::size_t k = 0; k < o.bones.size(); ++k) {
      const std::string& b = o.bones[k];
      fit::CtOptions ct;
      ct.sliceSpacing = o.sliceMm;
      ct.contourSpacing = o.spacingMm;
      ct.contourGrid = std::max(0.1, std::min(0.15, o.spacingMm));
      ct.noiseSigma = o.noiseMm;
      ct.seed = mix(o.seed + 7919ULL * static_cast<std::uint64_t>(s + 1));  // one scan per subject: shared planes
      const fit::CtSampling scan = fit::sampleWristBone(wrist, wrist.boneIndex(phantomNames().at(b)), 0, ct);
      const std::string file = id + "/" + b + ".xyz";
      if (broken && k == 0) {
        writeFileAtomically((root / file).string(), [](std::ostream& os) {
          os << "# a corrupt point cloud (phantom cohort, brokenSubjects)\n1.0 2.0 3.0\n4.0 five 6.0\n";
        });
      } else {
        writePointCloud((root / file).string(), scan.points);
      }
      bones[b] = {{"points", file}};
    }
    Json positions = Json::object();
    for (const std::string& p : o.positions)
      positions[p] = p == "neutral" ? std::string() : "motion/Motion_" + p + ".dat";
    subjects.push_back({{"id", id}, {"bones", bones}, {"positions", positions}});
  }
  writeFileAtomically((root / "truth.csv").string(), [&](std::ostream& os) { os << truth.str(); });

  Json cohort;
  cohort["format"] = "carpus-cohort";
  cohort["version"] = 1;
  cohort["generators"] = generators;
  if (pairs.empty()) cohort["pairs"] = "auto";
  else cohort["pairs"] = pairs;
  cohort["thresholds_mm"] = {1.0, 2.0};
  cohort["resolution"] = o.resolution;
  cohort["fit_levels"] = o.fitLevels;
  cohort["subjects"] = subjects;
  const std::string file = (root / "cohort.json").string();
  writeFileAtomically(file, [&](std::ostream& os) { os << cohort.dump(2) << '\n'; });
  return file;
}

}  // namespace carpus::cohort

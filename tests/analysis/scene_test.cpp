// Scene description files and the batch analysis over positions and pairs: poses from matrices
// and Motion files, automatic pairs, closed-form distances per position, thread independence,
// the report files, and clear errors for bad scene files.
#include "carpus/analysis/scene.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>

#include "carpus/analysis/batch.h"
#include "carpus/analysis/report.h"
#include "carpus/kinematics/pose_io.h"
#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"

namespace ca = carpus::analysis;
namespace fs = std::filesystem;
using carpus::kinematics::RigidTransform;
using ::testing::HasSubstr;

namespace {

carpus::PolygonMesh uvSphere(double r, int n) {
  carpus::PolygonMesh m;
  const double pi = 3.14159265358979323846;
  m.vertices.resize(2 + (n - 1) * 2 * n, 3);
  m.vertices.row(0) << 0, 0, r;
  for (int i = 1; i < n; ++i)
    for (int j = 0; j < 2 * n; ++j) {
      const double th = pi * i / n, ph = pi * j / n;
      m.vertices.row(1 + (i - 1) * 2 * n + j) << r * std::sin(th) * std::cos(ph), r * std::sin(th) * std::sin(ph),
          r * std::cos(th);
    }
  const int south = 1 + (n - 1) * 2 * n;
  m.vertices.row(south) << 0, 0, -r;
  auto id = [n](int i, int j) { return 1 + (i - 1) * 2 * n + (j % (2 * n)); };
  for (int j = 0; j < 2 * n; ++j) m.faces.push_back({0, id(1, j), id(1, j + 1)});
  for (int i = 1; i + 1 < n; ++i)
    for (int j = 0; j < 2 * n; ++j) m.faces.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)});
  for (int j = 0; j < 2 * n; ++j) m.faces.push_back({south, id(n - 1, j + 1), id(n - 1, j)});
  return m;
}

struct SceneDir {
  fs::path dir;
  SceneDir() {
    dir = fs::temp_directory_path() / ("carpus_scene_test_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    carpus::writeMesh((dir / "lun.ply").string(), uvSphere(6, 48));
    carpus::writeMesh((dir / "cap.ply").string(), uvSphere(5, 48));
    carpus::writeMesh((dir / "far.ply").string(), uvSphere(3, 12));
    // A Motion file: lun moves +2 mm in x; every other bone identity.
    carpus::kinematics::PoseSeries s("neutral");
    for (const auto& b : carpus::kinematics::motionFileBones()) s.setPose(b, "p1", RigidTransform());
    RigidTransform t;
    t.translation = Eigen::Vector3d(-2, 0, 0);
    s.setPose("lun", "p1", t);
    carpus::kinematics::writeMotionFile((dir / "Motion01.dat").string(), s, "p1");
  }
  ~SceneDir() { fs::remove_all(dir); }
  std::string write(const std::string& text, const std::string& name = "scene.json") const {
    const std::string p = (dir / name).string();
    std::ofstream(p) << text;
    return p;
  }
};

// cap at x = 12.5 (gap 1.5 to lun at the origin); in p1 lun moves -2 mm (gap 3.5); in p2 cap moves to
// x = 11.8 (gap 0.8).
const char* kScene = R"({
  "bones": {"lun": {"mesh": "lun.ply"}, "cap": {"mesh": "cap.ply"}, "far": {"mesh": "far.ply"}},
  "positions": {
    "neutral": {"poses": {"cap": [[1,0,0,12.5],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "far": [1,0,0,0, 0,1,0,40, 0,0,1,0, 0,0,0,1]}},
    "p1": {"motion": "Motion01.dat", "poses": {"cap": [[1,0,0,12.5],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "far": [1,0,0,0, 0,1,0,40, 0,0,1,0, 0,0,0,1]}},
    "p2": {"poses": {"cap": [[1,0,0,11.8],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "far": [1,0,0,0, 0,1,0,40, 0,0,1,0, 0,0,0,1]}}
  },
  "pairs": PAIRS,
  "thresholds_mm": [1, 2],
  "target_area_mm2": 5,
  "max_distance_mm": 6
})";

std::string scene(const std::string& pairs) {
  std::string s = kScene;
  s.replace(s.find("PAIRS"), 5, pairs);
  return s;
}

}  // namespace

TEST(Scene, ReadsBonesPosesMotionFilesAndPairs) {
  SceneDir d;
  const ca::Scene s = ca::readScene(d.write(scene(R"([["lun", "cap"]])")));
  ASSERT_EQ(s.bones.size(), 3u);
  EXPECT_EQ(s.bones[0].name(), "lun");
  EXPECT_EQ(s.positions, (std::vector<std::string>{"neutral", "p1", "p2"}));
  EXPECT_NEAR(s.poses[1][0].translation.x(), -2, 1e-15);  // from the Motion file
  EXPECT_NEAR(s.poses[2][1].translation.x(), 11.8, 1e-15);
  EXPECT_NEAR(s.poses[0][2].translation.y(), 40, 1e-15);  // flat 16-number form
  EXPECT_EQ(s.pairs, (std::vector<std::pair<int, int>>{{0, 1}}));
  ASSERT_EQ(s.warnings.size(), 0u);  // the Motion file names lun, cap; "far" has explicit poses
  EXPECT_EQ(s.thresholds, (std::vector<double>{1, 2}));
  ASSERT_TRUE(s.targetArea);
}

TEST(Scene, BatchGivesClosedFormDistancesPerPositionAndAutoPairs) {
  SceneDir d;
  const ca::Scene s = ca::readScene(d.write(scene("\"auto\"")));
  ca::AnalysisOptions o;
  o.threads = 1;
  const ca::SceneAnalysis a1 = ca::analyzeScene(s, o);
  ASSERT_EQ(a1.pairs, (std::vector<std::pair<int, int>>{{0, 1}}));  // "far" is 31 mm away
  const double expected[] = {1.5, 3.5, 0.8};
  for (int p = 0; p < 3; ++p) {
    const ca::PairResult& r = a1.at(p, 0);
    // uv-sphere meshes: the closest points lie on the equator vertices at (+-r, 0, 0) exactly.
    EXPECT_NEAR(r.minimum.distance, expected[p], 1e-9) << p;
    EXPECT_EQ(r.contacts.size(), 2u);
  }
  EXPECT_EQ(a1.at(1, 0).contacts[1].area, 0.0);  // gap 3.5 > 2
  EXPECT_GT(a1.at(2, 0).contacts[0].area, 0.0);
  ASSERT_TRUE(a1.at(2, 0).targetThreshold);
  o.threads = 2;
  const ca::SceneAnalysis a2 = ca::analyzeScene(s, o);
  for (std::size_t k = 0; k < a1.results.size(); ++k) {
    EXPECT_EQ(a1.results[k].minimum.distance, a2.results[k].minimum.distance);
    EXPECT_EQ(a1.results[k].contacts[0].area, a2.results[k].contacts[0].area);
    EXPECT_EQ(a1.results[k].contacts[0].centroid, a2.results[k].contacts[0].centroid);
  }
  // Report files.
  const fs::path out = d.dir / "out";
  const auto files = ca::writeReport(out.string(), s, a1);
  EXPECT_TRUE(fs::exists(out / "results.json"));
  EXPECT_TRUE(fs::exists(out / "results.csv"));
  EXPECT_TRUE(fs::exists(out / "maps" / "p2_lun_cap.vtk"));
  EXPECT_TRUE(fs::exists(out / "pictures" / "p2_lun_cap.png"));
  std::ifstream in(out / "results.json");
  const auto j = nlohmann::json::parse(in);
  ASSERT_EQ(j["results"].size(), 3u);
  EXPECT_EQ(j["results"][2]["position"], "p2");
  EXPECT_NEAR(j["results"][2]["min_distance_mm"].get<double>(), 0.8, 1e-9);
  EXPECT_EQ(j["results"][2]["contacts"][0]["threshold_mm"], 1.0);
  EXPECT_EQ(j["contact_paths"].size(), 2u);
  const carpus::PolygonMesh m = carpus::readMesh((out / "maps" / "p2_lun_cap.ply").string());
  ASSERT_GE(m.scalars.size(), 1u);
  EXPECT_EQ(m.scalars[0].name, "distance_mm");
  EXPECT_NEAR(m.scalars[0].values.minCoeff(), 0.8, 1e-9);
}

TEST(Scene, KeptMapsExpandToTheDirectMapsBitForBit) {
  SceneDir d;
  const ca::Scene s = ca::readScene(d.write(scene(R"([["lun", "cap"]])")));
  const ca::SceneAnalysis a = ca::analyzeScene(s, {});
  for (int p = 0; p < 3; ++p) {
    const ca::PairResult& r = a.at(p, 0);
    ASSERT_TRUE(r.map);
    ca::DistanceMapOptions o;
    o.maxDistance = s.maxDistance;
    o.threads = 1;
    const ca::DistanceMap direct = ca::distanceMap({&s.bones[0], s.poses[p][0]}, {{&s.bones[1], s.poses[p][1]}}, o);
    const ca::DistanceMap m = ca::expandMap(s, r);
    EXPECT_EQ(m.points, direct.points) << p;
    EXPECT_EQ(m.normals, direct.normals) << p;
    EXPECT_EQ(m.distance, direct.distance) << p;  // +inf == +inf beyond the cut-off
    EXPECT_EQ(m.nearest, direct.nearest) << p;
    EXPECT_EQ(m.closest, direct.closest) << p;
    EXPECT_EQ(m.penetrating, direct.penetrating);
    EXPECT_EQ(m.maxDistance, direct.maxDistance);
    // Only the near samples keep a closest point: far less than the full map's 6 columns + sites.
    const long long nearCount = (direct.nearest.array() >= 0).count();
    EXPECT_GT(nearCount, 0);
    EXPECT_EQ(static_cast<long long>(r.map->nearSamples.size()), nearCount);
    EXPECT_LT(r.map->bytes(), static_cast<std::size_t>(direct.points.size() * 8 * 3));
  }
  // A kept map meets the wrong bone or a broken map: clear errors, no out-of-range access.
  const ca::PairResult& r = a.at(0, 0);
  EXPECT_THAT([&] { ca::expandMap(s.bones[2].samples(), s.bones[2].sampleNormals(), RigidTransform(), *r.map); },
              ::testing::ThrowsMessage<carpus::InvalidInput>(HasSubstr("samples")));
  ca::KeptMap broken = *r.map;
  broken.nearSamples.back() = static_cast<int>(broken.distance.size());
  EXPECT_THAT([&] { ca::expandMap(s.bones[0].samples(), s.bones[0].sampleNormals(), RigidTransform(), broken); },
              ::testing::ThrowsMessage<carpus::InvalidInput>(HasSubstr("out of range")));
  // A map against two bones (far first, so cap is nearest index 1) has no compact form: refused.
  ca::DistanceMapOptions o2;
  o2.maxDistance = 50;
  const ca::DistanceMap two =
      ca::distanceMap({&s.bones[0], s.poses[0][0]}, {{&s.bones[2], s.poses[0][2]}, {&s.bones[1], s.poses[0][1]}}, o2);
  ASSERT_TRUE((two.nearest.array() == 1).any());
  EXPECT_THAT([&] { ca::KeptMap::of(two); }, ::testing::ThrowsMessage<carpus::InvalidInput>(HasSubstr("more than one bone")));
  ca::AnalysisOptions dropped;
  dropped.keepMaps = false;
  const ca::SceneAnalysis b = ca::analyzeScene(s, dropped);
  EXPECT_FALSE(b.at(0, 0).map);
  EXPECT_THAT([&] { ca::expandMap(s, b.at(0, 0)); }, ::testing::ThrowsMessage<carpus::InvalidInput>(HasSubstr("keepMaps")));
}

TEST(Scene, BadFilesGiveClearErrors) {
  SceneDir d;
  auto error = [&](const std::string& text) {
    try {
      ca::readScene(d.write(text, "bad.json"));
    } catch (const carpus::InvalidInput& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_THAT(error(scene(R"([["lun", "hamate"]])")), HasSubstr("pairs[0]: unknown bone 'hamate'; known bones: lun, cap, far"));
  EXPECT_THAT(error("{\"bones\": "), HasSubstr("bad.json: invalid JSON"));
  std::string nonRigid = scene("\"auto\"");
  nonRigid.replace(nonRigid.find("[[1,0,0,11.8]"), 13, "[[1.1,0,0,11.8]");
  EXPECT_THAT(error(nonRigid), HasSubstr("positions.p2.poses.cap"));
  std::string typo = scene("\"auto\"");
  typo.replace(typo.find("thresholds_mm"), 13, "threshold_mm");
  EXPECT_THAT(error(typo), HasSubstr("key 'threshold_mm': unknown key"));
  std::string missing = scene("\"auto\"");
  missing.replace(missing.find("lun.ply"), 7, "nope.ply");
  EXPECT_THAT(error(missing), HasSubstr("nope.ply"));
  std::string big = scene("\"auto\"");
  big.replace(big.find("[1, 2]"), 6, "[1, 7]");
  EXPECT_THAT(error(big), HasSubstr("contact threshold 7 mm must be in (0, max distance 6 mm)"));
  EXPECT_THAT(error(scene("[]")), HasSubstr("pairs"));
  EXPECT_THROW(ca::readScene((d.dir / "absent.json").string()), carpus::InvalidInput);
}

// Inputs the scene fuzzer found (fuzz/regressions/scene/): each must give a clean InvalidInput that
// names the file, never another exception type.
TEST(Scene, FuzzerRegressionInputs) {
  const fs::path dir = fs::path(CARPUS_SOURCE_DIR) / "fuzz" / "regressions" / "scene";
  ASSERT_TRUE(fs::is_directory(dir)) << dir;
  int n = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    std::ifstream in(e.path(), std::ios::binary);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::string message = "no error";
    try {
      ca::parseScene(text, "regression.json", dir.string());
    } catch (const carpus::InvalidInput& ex) {
      message = ex.what();
    }
    EXPECT_THAT(message, HasSubstr("regression.json: invalid JSON")) << e.path();
    ++n;
  }
  EXPECT_GE(n, 1);
}

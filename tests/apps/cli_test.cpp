// End-to-end tests of the `carpus` command-line tool: runs the built executable (CARPUS_CLI) in a
// temporary folder, parses its JSON and checks the numbers against counts computed here, directly
// from the generator OBJ files; and checks that every kind of bad input gives a non-zero exit, one
// line "carpus: error: ..." on stderr and no output file.

#include <Eigen/Geometry>
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "cli_run.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

const std::string kGenerators = std::string(CARPUS_SOURCE_DIR) + "/data/generators/";

using carpus::test::readText;

std::string quote(const std::string& s) { return carpus::test::shellQuote(s); }

int countLines(const std::string& s) {
  int n = 0;
  for (char c : s) n += (c == '\n');
  if (!s.empty() && s.back() != '\n') ++n;
  return n;
}

// Counts of a polygon mesh read from an OBJ file independently of carpus, and the counts of its
// Catmull-Clark refinements.
struct MeshCounts {
  long vertices = 0, edges = 0, faces = 0;
  long faceDegreeSum = 0;
  int boundaryLoops = 0;
  int genus = 0;
};

MeshCounts objCounts(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in) << path;
  std::vector<std::vector<long>> faces;
  long nv = 0;
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    std::string tag;
    ls >> tag;
    if (tag == "v") {
      ++nv;
    } else if (tag == "f") {
      std::vector<long> f;
      std::string w;
      while (ls >> w) f.push_back(std::stol(w.substr(0, w.find('/'))) - 1);
      faces.push_back(f);
    }
  }
  MeshCounts c;
  c.vertices = nv;
  c.faces = static_cast<long>(faces.size());
  std::map<std::pair<long, long>, int> directed;
  for (const auto& f : faces) {
    c.faceDegreeSum += static_cast<long>(f.size());
    for (std::size_t i = 0; i < f.size(); ++i) ++directed[{f[i], f[(i + 1) % f.size()]}];
  }
  std::set<std::pair<long, long>> undirected;
  std::map<long, long> boundaryNext;  // boundary half-edge a -> b (no twin b -> a)
  for (const auto& [e, n] : directed) {
    undirected.insert({std::min(e.first, e.second), std::max(e.first, e.second)});
    if (!directed.count({e.second, e.first})) boundaryNext[e.first] = e.second;
  }
  c.edges = static_cast<long>(undirected.size());
  std::set<long> seen;
  for (const auto& [start, unused] : boundaryNext) {
    if (seen.count(start)) continue;
    ++c.boundaryLoops;
    for (long v = start; !seen.count(v); v = boundaryNext.at(v)) seen.insert(v);
  }
  const long chi = c.vertices - c.edges + c.faces;
  c.genus = static_cast<int>((2 - chi - c.boundaryLoops) / 2);  // the test generators are connected
  return c;
}

// Manifold polyhedron after `levels` Catmull-Clark steps: vertices (charts), edges, quads.
struct Refined {
  long vertices, edges, quads;
};

Refined refine(const MeshCounts& g, int levels) {
  Refined r{g.vertices + g.edges + g.faces, 2 * g.edges + g.faceDegreeSum, g.faceDegreeSum};
  for (int l = 1; l < levels; ++l) r = {r.vertices + r.edges + r.quads, 2 * r.edges + 4 * r.quads, 4 * r.quads};
  return r;
}

using carpus::test::CliRun;

class CliTest : public carpus::test::CliFolderTest {
 protected:
  json carpusJson(const std::string& args) const {
    const CliRun r = carpus(args);
    EXPECT_EQ(r.code, 0) << "carpus " << args << "\nstderr: " << r.err;
    EXPECT_EQ(countLines(r.out), 1) << r.out;
    try {
      return json::parse(r.out);
    } catch (const std::exception& e) {
      ADD_FAILURE() << "carpus " << args << ": stdout is not JSON (" << e.what() << "): " << r.out;
      return json::object();
    }
  }

  // A failed run: the exit code, one error line naming what is wrong, and no output written.
  void expectFailure(const CliRun& r, int code, const std::vector<std::string>& mentions) const {
    EXPECT_EQ(r.code, code) << r.err;
    EXPECT_EQ(countLines(r.err), 1) << r.err;
    EXPECT_EQ(r.err.rfind("carpus: error: ", 0), 0u) << r.err;
    EXPECT_TRUE(r.out.empty()) << r.out;
    for (const std::string& m : mentions) EXPECT_NE(r.err.find(m), std::string::npos) << "'" << m << "' in " << r.err;
  }

  void writeFile(const std::string& name, const std::string& content) const {
    std::ofstream(dir_ / name, std::ios::binary) << content;
  }
};

// surface -> tessellate -> inspect on one generator, with the counts checked against `g`.
void checkPipeline(const CliTest& t, const json& surface, const json& tess, const json& info,
                   const MeshCounts& g, int levels, int k, int resolution) {
  const Refined m = refine(g, levels);
  for (const json* j : {&surface, &info}) {
    EXPECT_EQ((*j)["quads"], m.quads);
    EXPECT_EQ((*j)["charts"], m.vertices);
    EXPECT_EQ((*j)["generator_vertices"], g.vertices);
    EXPECT_EQ((*j)["generator_faces"], g.faces);
    EXPECT_EQ((*j)["generator_edges"], g.edges);
    EXPECT_EQ((*j)["genus"], g.genus);
    EXPECT_EQ((*j)["boundary_loops"], g.boundaryLoops);
    EXPECT_EQ((*j)["levels"], levels);
    if (k > 0) {
      EXPECT_EQ((*j)["k"], k);
      EXPECT_EQ((*j)["degree"], k + 1);
      EXPECT_EQ((*j)["grid"], k + 3);
    } else {
      EXPECT_EQ((*j)["k"], "inf");
      EXPECT_EQ((*j)["degree"], 5);
      EXPECT_EQ((*j)["grid"], 6);
    }
  }
  (void)t;
  // Every manifold vertex is counted once in the valence histograms; valences sum to 4 * quads.
  long counted = 0, incidences = 0, boundaryVertices = 0;
  for (const char* key : {"valences", "boundary_valences"})
    for (const auto& [valence, count] : info[key].items()) {
      counted += count.get<long>();
      incidences += std::stol(valence) * count.get<long>();
      if (std::string(key) == "boundary_valences") boundaryVertices += count.get<long>();
    }
  EXPECT_EQ(counted, m.vertices);
  EXPECT_EQ(incidences, 4 * m.quads);
  EXPECT_EQ(boundaryVertices > 0, g.boundaryLoops > 0);

  EXPECT_LE(info["partition_of_unity_max_error"].get<double>(), 1e-13);
  const int orders = (k > 0 ? k : 4) + 1;
  ASSERT_EQ(info["continuity_jumps"].size(), static_cast<std::size_t>(orders));
  for (int j = 0; j < orders; ++j) EXPECT_LT(info["continuity_jumps"][j].get<double>(), 1e-8) << "order " << j;
  EXPECT_GT(info["continuity_edge_points"].get<long>(), 0);
  EXPECT_GT(info["bbox_diagonal_mm"].get<double>(), 5.0);
  EXPECT_LT(info["bbox_diagonal_mm"].get<double>(), 100.0);

  const long N = resolution;
  EXPECT_EQ(tess["resolution"], N);
  EXPECT_EQ(tess["quads"], m.quads);
  EXPECT_EQ(tess["faces"], 2 * N * N * m.quads);
  EXPECT_EQ(tess["vertices"], m.vertices + m.edges * (N - 1) + m.quads * (N - 1) * (N - 1));
}

TEST_F(CliTest, Genus2SurfaceTessellateInspect) {
  const std::string gen = kGenerators + "genus2.obj";
  const MeshCounts g = objCounts(gen);
  EXPECT_EQ(g.genus, 2);
  EXPECT_EQ(g.boundaryLoops, 0);
  const json s = carpusJson("surface " + quote(gen) + " -o g2.surface");
  ASSERT_TRUE(fs::exists(dir_ / "g2.surface"));
  const json tess = carpusJson("tessellate g2.surface -o g2.ply --resolution 4");
  ASSERT_TRUE(fs::exists(dir_ / "g2.ply"));
  const json info = carpusJson("inspect g2.surface");
  checkPipeline(*this, s, tess, info, g, 1, 2, 4);
  EXPECT_EQ(info["genus"], 2);
  EXPECT_EQ(tess["scalars"], json({"mean_curvature", "gaussian_curvature"}));
  const std::string ply = readText(dir_ / "g2.ply");
  EXPECT_NE(ply.find("property double mean_curvature"), std::string::npos);
  EXPECT_NE(ply.find("property double gaussian_curvature"), std::string::npos);
}

TEST_F(CliTest, TubeWithBoundarySurfaceTessellateInspect) {
  const std::string gen = kGenerators + "tube.obj";
  const MeshCounts g = objCounts(gen);
  EXPECT_EQ(g.genus, 0);
  EXPECT_EQ(g.boundaryLoops, 1);
  const json s = carpusJson("surface " + quote(gen) + " -o tube.surface");
  const json tess = carpusJson("tessellate tube.surface -o tube.vtk -r 3");
  const json info = carpusJson("inspect tube.surface --samples 20000");
  checkPipeline(*this, s, tess, info, g, 1, 2, 3);
  EXPECT_GT(info["boundary_valences"].size(), 0u);
  const std::string vtk = readText(dir_ / "tube.vtk");
  EXPECT_NE(vtk.find("SCALARS mean_curvature"), std::string::npos);
}

TEST_F(CliTest, TwoLevelsAndOtherContinuities) {
  const std::string gen = kGenerators + "tube.obj";
  const MeshCounts g = objCounts(gen);
  {
    const json s = carpusJson("surface " + quote(gen) + " -o l2.surface --levels 2 --k 3");
    const json tess = carpusJson("tessellate l2.surface -o l2.stl -r 2");
    EXPECT_EQ(tess["scalars"].size(), 0u);  // STL has no per-vertex data
    const json info = carpusJson("inspect l2.surface --samples 20000");
    checkPipeline(*this, s, tess, info, g, 2, 3, 2);
    EXPECT_EQ(info["quads"], 4 * g.faceDegreeSum);
  }
  {
    const json s = carpusJson("surface " + quote(gen) + " -o inf.surface --k inf");
    const json tess = carpusJson("tessellate inf.surface -o inf.obj -r 1");
    const json info = carpusJson("inspect inf.surface");
    checkPipeline(*this, s, tess, info, g, 1, 0, 1);
  }
}

TEST_F(CliTest, EveryBundledGeneratorLoads) {
  const std::map<std::string, int> genus = {
      {"cube", 0}, {"genus1", 1}, {"genus2", 2}, {"tube", 0}, {"octahedron", 0}};
  for (const auto& [name, expected] : genus) {
    const MeshCounts g = objCounts(kGenerators + name + ".obj");
    EXPECT_EQ(g.genus, expected) << name;
    const json s = carpusJson("surface " + quote(kGenerators + name + ".obj") + " -o " + name + ".surface");
    EXPECT_EQ(s["genus"], expected) << name;
    EXPECT_EQ(s["quads"], g.faceDegreeSum) << name;
    EXPECT_EQ(s["boundary_loops"], name == "tube" ? 1 : 0) << name;
  }
}

TEST_F(CliTest, RepeatedVertexInAFaceIsRejected) {
  writeFile("repeated.obj",
            "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\n"
            "f 1 3 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n");
  const CliRun r = carpus("surface repeated.obj -o out.surface");
  expectFailure(r, 1, {"repeated.obj", "repeated vertex"});
  EXPECT_FALSE(fs::exists(dir_ / "out.surface"));
}

TEST_F(CliTest, MissingInputFiles) {
  expectFailure(carpus("surface no-such-file.obj -o out.surface"), 1, {"no-such-file.obj"});
  expectFailure(carpus("tessellate no-such.surface -o out.ply"), 1, {"no-such.surface"});
  expectFailure(carpus("inspect no-such.surface"), 1, {"no-such.surface"});
  EXPECT_TRUE(files().empty());
}

TEST_F(CliTest, BadOptionValuesAreUsageErrors) {
  const std::string gen = quote(kGenerators + "cube.obj");
  expectFailure(carpus("surface " + gen + " -o out.surface --k 0"), 2, {"--k", "0"});
  expectFailure(carpus("surface " + gen + " -o out.surface --k fast"), 2, {"--k"});
  expectFailure(carpus("surface " + gen + " -o out.surface --levels 0"), 2, {"--levels"});
  expectFailure(carpus("surface " + gen + " -o out.surface --k 3 --degree 3"), 2, {"--degree"});
  expectFailure(carpus("surface " + gen), 2, {"--output"});
  expectFailure(carpus("surface"), 2, {"generator"});
  expectFailure(carpus("tessellate x.surface -o out.off"), 2, {".off"});
  expectFailure(carpus("frobnicate"), 2, {"frobnicate"});
  expectFailure(carpus(""), 2, {"command"});
  expectFailure(carpus("inspect --no-such-option x.surface"), 2, {"--no-such-option"});
  EXPECT_TRUE(files().empty());
}

TEST_F(CliTest, UnwritableOutputLeavesNoFile) {
  const std::string gen = quote(kGenerators + "cube.obj");
  expectFailure(carpus("surface " + gen + " -o missing-folder/out.surface"), 1, {"missing-folder"});
  EXPECT_FALSE(fs::exists(dir_ / "missing-folder"));
  writeFile("plain-file", "not a folder\n");
  expectFailure(carpus("surface " + gen + " -o plain-file/out.surface"), 1, {"plain-file"});
  ASSERT_EQ(carpus("surface " + gen + " -o cube.surface").code, 0);
  expectFailure(carpus("tessellate cube.surface -o missing-folder/out.ply"), 1, {"missing-folder"});
  expectFailure(carpus("demo -o plain-file/demo"), 1, {"plain-file"});
  // Only the inputs remain: no output, no temporary file.
  std::vector<std::string> names = files();
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"cube.surface", "plain-file"}));
}

TEST_F(CliTest, HelpForEveryCommand) {
  for (const std::string& cmd : {"", "surface ", "tessellate ", "inspect ", "demo "}) {
    const CliRun r = carpus(cmd + "--help");
    EXPECT_EQ(r.code, 0) << cmd;
    EXPECT_NE(r.out.find("Usage: carpus"), std::string::npos) << cmd << r.out;
    EXPECT_TRUE(r.err.empty()) << r.err;
  }
  const CliRun r = carpus("--help");
  for (const char* name : {"surface", "tessellate", "inspect", "demo"})
    EXPECT_NE(r.out.find(name), std::string::npos) << name;
}

// The whole demo (all ten positions, as `carpus demo` runs by default): every bone in every
// position within 0.5 degree and 0.2 mm of the phantom's motion (issue #6). Left out of the
// sanitizer run (docs/reliability.md); the test above runs the same pipeline there.
TEST_F(CliTest, DemoRecoversThePhantomMotionInAllTenPositions) {
  const CliRun r = carpus("demo -o demo-all --no-pictures -q");
  ASSERT_EQ(r.code, 0) << r.err;
  const json summary = json::parse(readText(dir_ / "demo-all" / "summary.json"));
  ASSERT_EQ(summary["pose_errors"]["per_bone"].size(), 9u * 15u);
  for (const auto& e : summary["pose_errors"]["per_bone"]) {
    EXPECT_LT(e["rotation_deg"].get<double>(), 0.5) << e["bone"] << " " << e["position"];
    EXPECT_LT(e["translation_mm"].get<double>(), 0.2) << e["bone"] << " " << e["position"];
  }
  EXPECT_EQ(summary["results"].size(), 10u * summary["pairs"].size());
}

TEST_F(CliTest, DemoRunsTheWristPipelineAndRecoversThePhantomMotion) {
  const CliRun r = carpus("demo -o demo-out --positions 3 -q");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("carpus demo: phantom wrist"), std::string::npos) << r.out;
  for (const char* name : {"summary.json", "report.html", "results.json", "results.csv", "scene.json", "poses.json",
                           "bones/lun.surface", "scans/flex20/cap.xyz", "maps/flex20_lun_cap.vtk",
                           "pictures/flex20_lun_cap.png", "Motion_flex40.dat"})
    EXPECT_TRUE(fs::is_regular_file(dir_ / "demo-out" / name)) << name;
  const json summary = json::parse(readText(dir_ / "demo-out" / "summary.json"));
  // Every articulating pair in every position, with the contact thresholds.
  ASSERT_EQ(summary["results"].size(), 3u * summary["pairs"].size());
  ASSERT_GE(summary["pairs"].size(), 20u);
  for (const auto& res : summary["results"]) {
    ASSERT_EQ(res["contacts"].size(), 2u);
    EXPECT_EQ(res["contacts"][0]["threshold_mm"], 1.0);
    ASSERT_TRUE(res["min_distance_mm"].is_number()) << res["pair"];
    // The phantom's joint spaces are >= 0.3 mm (1-2.2 mm at neutral); the fitted bones differ by their fit error.
    EXPECT_GT(res["min_distance_mm"].get<double>(), -0.15) << res["position"] << res["pair"];
    EXPECT_LT(res["min_distance_mm"].get<double>(), 5.0) << res["position"] << res["pair"];
  }
  // Recovered poses against the phantom's truth (issue #6): translation (at the bone centroid) within
  // 0.2 mm and rotation within 0.5 degree for every bone (docs/cli.md, "demo").
  EXPECT_LT(summary["pose_errors"]["max_translation_mm"].get<double>(), 0.2);
  EXPECT_LT(summary["pose_errors"]["max_rotation_deg"].get<double>(), 0.5);
  for (const auto& e : summary["pose_errors"]["per_bone"])
    EXPECT_LT(e["rotation_deg"].get<double>(), 0.5) << e["bone"] << " " << e["position"];
  // The capitate follows the hand: its ISB flexion angle equals the phantom's hand flexion.
  for (const auto& k : summary["kinematics"])
    EXPECT_NEAR(k["capitate_angles_deg"]["flexion"].get<double>(), k["phantom_flexion_deg"].get<double>(), 1.0)
        << k["position"];
  // The written scene repeats the analysis with `carpus analyze`.
  const CliRun again = carpus("analyze demo-out/scene.json -o again --no-pictures -q");
  ASSERT_EQ(again.code, 0) << again.err;
  const json s2 = json::parse(readText(dir_ / "again" / "summary.json"));
  ASSERT_EQ(s2["results"].size(), summary["results"].size());
  for (std::size_t i = 0; i < s2["results"].size(); ++i)
    EXPECT_NEAR(s2["results"][i]["min_distance_mm"].get<double>(), summary["results"][i]["min_distance_mm"].get<double>(), 1e-6);
}

}  // namespace

// An open mesh (the phantom radius's truth, 135k vertices, cut at z = -22 mm) with the open radius
// generator: the mesh's rim becomes the data boundary, and the fitted surface ends at the cut.
TEST_F(CliTest, FitOfAnOpenMeshUsesItsRimAsTheDataBoundary) {
  carpusJson("phantom --shape radius --spacing-mm 0.3 -o rad");
  const json f = carpusJson("fit rad/truth.ply -g rad/generator.obj -o rad.surface --levels 1 -q");
  EXPECT_GT(f["data_boundary_points"].get<int>(), 50);
  EXPECT_LT(f["uncovered_fraction"].get<double>(), 0.01);
  // The lowest z of a tessellation written as OBJ text ("v x y z" lines).
  auto lowestZ = [&](const std::string& obj) {
    std::istringstream in(readText(dir_ / obj));
    std::string line;
    double z = 1e300;
    while (std::getline(in, line))
      if (line.rfind("v ", 0) == 0) {
        std::istringstream v(line.substr(2));
        double x, y, zz;
        v >> x >> y >> zz;
        z = std::min(z, zz);
      }
    return z;
  };
  carpusJson("tessellate rad.surface -o rad_fit.obj");
  const double lowest = lowestZ("rad_fit.obj");
  // Level 1 alone ends 0.02 mm below the cut (0.43 mm with --boundary-weight 0; tests/fit compares
  // the two on all levels).
  EXPECT_NEAR(lowest, -22.0, 0.1) << "the fitted open end should stop at the cut";
  expectFailure(carpus("fit rad/truth.ply -g rad/generator.obj -o x.surface --boundary-weight -1"), 2, {"boundary-weight"});
}

TEST_F(CliTest, PhantomFitDistancePipeline) {
  const json ph = carpusJson("phantom --shape lunate --noise-mm 0.02 --seed 4 -o ph");
  ASSERT_GT(ph["points"].get<int>(), 1000);
  const double floor = ph["noise_floor_mm"].get<double>();
  const json f = carpusJson("fit ph/points.xyz -g ph/generator.obj -o lun.surface --report r.json -q");
  EXPECT_EQ(f["levels"].size(), 4u);  // alignment + 3 levels
  const double mean = f["final"]["mean_mm"].get<double>();
  EXPECT_LT(mean, 3.0 * floor) << "noise floor " << floor;  // pipeline check; accuracy is tested in tests/fit
  const json report = json::parse(readText(dir_ / "r.json"));
  for (const char* key : {"iterations", "seconds", "mean_mm", "rms_mm", "p95_mm", "max_mm", "ci95_mm"})
    EXPECT_TRUE(report["final"].contains(key)) << key;
  // The matching generator covers the data: no part of the surface far from it, no warning.
  EXPECT_LT(report["uncovered_fraction"].get<double>(), 0.01);
  EXPECT_GT(report["uncovered_distance_mm"].get<double>(), 0.5);
  EXPECT_TRUE(report["warnings"].empty()) << report["warnings"].dump();
  // A genus-1 generator on the genus-0 lunate: a warning on stderr and in the report, exit 0.
  const json wrong = carpusJson("fit ph/points.xyz -g " + kGenerators + "genus1.obj -o wrong.surface -q");
  EXPECT_GT(wrong["uncovered_fraction"].get<double>(), 0.01);
  ASSERT_EQ(wrong["warnings"].size(), 1u);
  EXPECT_NE(wrong["warnings"][0].get<std::string>().find("topology (genus 1"), std::string::npos)
      << wrong["warnings"][0].get<std::string>();
  // Point files have no boundary; the closed lunate generator takes none either.
  EXPECT_EQ(f["data_boundary_points"].get<int>(), 0);
  const json d = carpusJson("distance lun.surface ph/points.xyz -o d.csv --threads 2");
  EXPECT_EQ(d["count"].get<int>(), ph["points"].get<int>());
  EXPECT_NEAR(d["mean_abs_mm"].get<double>(), mean, 1e-9);  // the same exact closest points as the fit's report
  const std::string csv = readText(dir_ / "d.csv");
  EXPECT_EQ(csv.substr(0, csv.find('\n')), "i,signed_mm,quad,s,t,x,y,z,nx,ny,nz");
  EXPECT_EQ(countLines(csv), ph["points"].get<int>() + 1);
  // Thread count does not change the answers.
  const json d1 = carpusJson("distance lun.surface ph/points.xyz -o d1.csv --threads 1");
  EXPECT_EQ(readText(dir_ / "d1.csv"), csv);
  // --exact (every candidate refined): data this close to the surface have short candidate lists, so
  // the same distances as the default's.
  EXPECT_FALSE(d["exact"].get<bool>());
  const json de = carpusJson("distance lun.surface ph/points.xyz --exact");
  EXPECT_TRUE(de["exact"].get<bool>());
  EXPECT_NEAR(de["mean_abs_mm"].get<double>(), d["mean_abs_mm"].get<double>(), 1e-12);
  EXPECT_NEAR(de["max_abs_mm"].get<double>(), d["max_abs_mm"].get<double>(), 1e-12);
  // A NaN row names the point.
  writeFile("bad.xyz", "0 0 0\n1 2 nan\n");
  const CliRun bad = carpus("distance lun.surface bad.xyz -o out.csv");
  EXPECT_NE(bad.code, 0);
  EXPECT_NE(bad.err.find("bad.xyz"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(dir_ / "out.csv"));
  // Too few points for a fit.
  writeFile("few.xyz", "0 0 0\n1 0 0\n0 1 0\n");
  expectFailure(carpus("fit few.xyz -g ph/generator.obj -o x.surface"), 1, {"at least 20"});
  EXPECT_FALSE(fs::exists(dir_ / "x.surface"));
}

// --dense: the dense-scan preset (docs/fit.md) with two refinement steps unless --refinement is given.
TEST_F(CliTest, FitDensePresetAndRefinementOverride) {
  const json ph = carpusJson("phantom --shape lunate --noise-mm 0.02 --seed 4 -o ph");
  const double floor = ph["noise_floor_mm"].get<double>();
  const json base = carpusJson("fit ph/points.xyz -g ph/generator.obj -o base.surface -q");
  const json dense = carpusJson("fit ph/points.xyz -g ph/generator.obj -o dense.surface --dense --refinement 1 -q");
  // Both near the noise floor (measured 1.42 x and 1.54 x), neither below it.
  for (const json* j : {&base, &dense}) {
    EXPECT_LT((*j)["final"]["mean_mm"].get<double>(), 2.0 * floor);
    EXPECT_GT((*j)["final"]["mean_mm"].get<double>(), 0.9 * floor);
  }
  EXPECT_EQ(carpusJson("inspect dense.surface")["charts"].get<int>(), carpusJson("inspect base.surface")["charts"].get<int>());
  // The preset's one level-3 step, and its override.
  ASSERT_EQ(dense["levels"].size(), 4u);
  EXPECT_EQ(dense["levels"][3]["iterations"].get<int>(), 1);
  EXPECT_EQ(dense["status"].get<std::string>(), "Success");
  const json capped = carpusJson("fit ph/points.xyz -g ph/generator.obj -o capped.surface --level3-iterations 1 -q");
  EXPECT_EQ(capped["levels"][3]["iterations"].get<int>(), 1);
  expectFailure(carpus("fit ph/points.xyz -g ph/generator.obj -o bad.surface --level3-iterations -1 -q"), 2,
                {"--level3-iterations"});
  EXPECT_FALSE(fs::exists(dir_ / "bad.surface"));
  carpusJson("fit ph/points.xyz -g ph/generator.obj -o dense2.surface --dense --levels 1 -q");
  EXPECT_EQ(carpusJson("inspect dense2.surface")["charts"].get<int>(),
            4 * carpusJson("inspect base.surface")["charts"].get<int>() - 6);  // one more Catmull-Clark step
}

// Gross outliers: a stray point a metre off the bone is left out of the fit (named in the JSON and a
// warning) but counted in `final`; a coordinate beyond 1e150 mm is bad input naming the file.
TEST_F(CliTest, FitLeavesGrossOutliersOutAndRejectsHugeCoordinates) {
  const json ph = carpusJson("phantom --shape lunate --noise-mm 0.02 --seed 4 -o ph");
  const int n = ph["points"].get<int>();
  writeFile("stray.xyz", readText(dir_ / "ph/points.xyz") + "1000 0 0\n");
  const json f = carpusJson("fit stray.xyz -g ph/generator.obj -o stray.surface -q");
  EXPECT_EQ(f["count"].get<int>(), n + 1);
  EXPECT_EQ(f["gross_outliers"].get<int>(), 1);
  ASSERT_EQ(f["gross_outlier_points"].size(), 1u);
  EXPECT_EQ(f["gross_outlier_points"][0].get<int>(), n);
  ASSERT_FALSE(f["warnings"].empty());
  EXPECT_NE(f["warnings"][0].get<std::string>().find("gross outliers"), std::string::npos) << f["warnings"].dump();
  EXPECT_GT(f["final"]["max_mm"].get<double>(), 980.0);  // the stray point's own distance
  EXPECT_LT(f["levels"][3]["max_mm"].get<double>(), 1.0);  // the levels fit the bone's points
  // The bone's points lie as close to this surface as to the fit without the stray point.
  carpusJson("fit ph/points.xyz -g ph/generator.obj -o clean.surface -q");
  const double clean = carpusJson("distance clean.surface ph/points.xyz")["mean_abs_mm"].get<double>();
  EXPECT_LT(carpusJson("distance stray.surface ph/points.xyz")["mean_abs_mm"].get<double>(), 1.2 * clean);
  // The final report's totals.
  int iterations = 0;
  for (std::size_t l = 1; l < f["levels"].size(); ++l) iterations += f["levels"][l]["iterations"].get<int>();
  EXPECT_EQ(f["final"]["iterations"].get<int>(), iterations);
  EXPECT_DOUBLE_EQ(f["final"]["seconds"].get<double>(), f["seconds"].get<double>());
  // Off: every point is fitted.
  const json off = carpusJson("fit stray.xyz -g ph/generator.obj -o off.surface --gross-outlier-factor 0 -q");
  EXPECT_EQ(off["gross_outliers"].get<int>(), 0);
  expectFailure(carpus("fit stray.xyz -g ph/generator.obj -o neg.surface --gross-outlier-factor -1 -q"), 2,
                {"--gross-outlier-factor"});
  EXPECT_FALSE(fs::exists(dir_ / "neg.surface"));
  // Beyond the range where squared distances are finite.
  writeFile("huge.xyz", readText(dir_ / "ph/points.xyz") + "1e155 0 0\n");
  expectFailure(carpus("fit huge.xyz -g ph/generator.obj -o huge.surface -q"), 1,
                {"huge.xyz", "data point " + std::to_string(n), "beyond 1e150 mm"});
  EXPECT_FALSE(fs::exists(dir_ / "huge.surface"));
  expectFailure(carpus("distance clean.surface huge.xyz -o huge.csv"), 1,
                {"huge.xyz", "point " + std::to_string(n), "beyond 1e150 mm"});
  EXPECT_FALSE(fs::exists(dir_ / "huge.csv"));
}

TEST_F(CliTest, ConvertBetweenFormats) {
  const std::string real = std::string(CARPUS_SHARED_DATA_DIR) + "/manske-carpal/ControlSample1_R_Lunate_Mesh.vtk";
  std::string input = kGenerators + "genus2.obj";
  long vertices = objCounts(input).vertices, faces = objCounts(input).faces;
  if (fs::exists(real)) {  // the real bone: 9988 vertices, 19972 triangles (SOURCE.md)
    input = real;
    vertices = 9988;
    faces = 19972;
  }
  const json a = carpusJson("convert " + quote(input) + " bone.ply");
  EXPECT_EQ(a["vertices"].get<long>(), vertices);
  EXPECT_EQ(a["faces"].get<long>(), faces);
  const json b = carpusJson("convert bone.ply bone.vtk --vtk-binary");
  EXPECT_EQ(b["faces"].get<long>(), faces);
  const json c = carpusJson("convert bone.vtk bone.xyz");
  EXPECT_EQ(c["vertices"].get<long>(), vertices);
  EXPECT_EQ(countLines(readText(dir_ / "bone.xyz")), vertices);
  expectFailure(carpus("convert bone.ply bone.abc"), 2, {"bone.abc", "unsupported output format"});
  EXPECT_FALSE(fs::exists(dir_ / "bone.abc"));
  writeFile("broken.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n");
  expectFailure(carpus("convert broken.ply out.obj"), 1, {"broken.ply"});
  EXPECT_FALSE(fs::exists(dir_ / "out.obj"));
}

namespace {

Eigen::Matrix3d rotationAbout(const Eigen::Vector3d& axis, double degrees) {
  return Eigen::AngleAxisd(degrees * 3.14159265358979323846 / 180.0, axis.normalized()).toRotationMatrix();
}

// Reads "x y z" lines.
Eigen::MatrixX3d readXyz(const fs::path& path) {
  std::ifstream in(path);
  std::vector<Eigen::Vector3d> pts;
  double x, y, z;
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    if (ls >> x >> y >> z) pts.emplace_back(x, y, z);
  }
  Eigen::MatrixX3d P(static_cast<Eigen::Index>(pts.size()), 3);
  for (std::size_t i = 0; i < pts.size(); ++i) P.row(static_cast<Eigen::Index>(i)) = pts[i].transpose();
  return P;
}

void writeXyz(const fs::path& path, const Eigen::MatrixX3d& P) {
  std::ofstream out(path);
  out.precision(17);
  for (Eigen::Index i = 0; i < P.rows(); ++i) out << P(i, 0) << ' ' << P(i, 1) << ' ' << P(i, 2) << '\n';
}

// Moves P by (R, t), removes the 30% of points beyond a plane, adds Gaussian noise.
Eigen::MatrixX3d moveAndCrop(const Eigen::MatrixX3d& P, const Eigen::Matrix3d& R, const Eigen::Vector3d& t,
                             double noise, unsigned seed) {
  const Eigen::RowVector3d c = P.colwise().mean();
  std::vector<double> proj(P.rows());
  for (Eigen::Index i = 0; i < P.rows(); ++i) proj[i] = (P.row(i) - c).dot(Eigen::RowVector3d(1, 0.3, 0.2));
  std::vector<double> sorted = proj;
  std::sort(sorted.begin(), sorted.end());
  const double cut = sorted[static_cast<std::size_t>(0.7 * static_cast<double>(sorted.size()))];
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, noise);
  std::vector<Eigen::Vector3d> kept;
  for (Eigen::Index i = 0; i < P.rows(); ++i)
    if (proj[i] <= cut) kept.push_back(R * P.row(i).transpose() + t + Eigen::Vector3d(g(rng), g(rng), g(rng)));
  Eigen::MatrixX3d Q(static_cast<Eigen::Index>(kept.size()), 3);
  for (std::size_t i = 0; i < kept.size(); ++i) Q.row(static_cast<Eigen::Index>(i)) = kept[i].transpose();
  return Q;
}

void expectPose(const json& pose, const Eigen::Matrix3d& R, const Eigen::Vector3d& t, double maxDegrees, double maxMm) {
  Eigen::Matrix3d Rm;
  Eigen::Vector3d tm;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) Rm(r, c) = pose["matrix"][r][c].get<double>();
    tm[r] = pose["matrix"][r][3].get<double>();
  }
  const double angle = Eigen::AngleAxisd(Rm.transpose() * R).angle() * 180.0 / 3.14159265358979323846;
  EXPECT_LT(angle, maxDegrees);
  EXPECT_LT((tm - t).norm(), maxMm);
}

}  // namespace

TEST_F(CliTest, RegisterAPhantomBoneMovedByAKnownMotion) {
  carpusJson("phantom --shape capitate --noise-mm 0.02 --seed 2 -o cap");
  carpusJson("fit cap/points.xyz -g cap/generator.obj -o cap.surface -q");
  // The same bone scanned again: new CT samples (other slice offset and noise), moved, 30% missing.
  carpusJson("phantom --shape capitate --noise-mm 0.02 --seed 9 -o cap2");
  const Eigen::Matrix3d R = rotationAbout(Eigen::Vector3d(0.3, -0.5, 0.8), 35.0);
  const Eigen::Vector3d t(6.0, -4.0, 7.5);
  writeXyz(dir_ / "moved.xyz", moveAndCrop(readXyz(dir_ / "cap2/points.xyz"), R, t, 0.0, 1));
  const json pose = carpusJson("register cap.surface moved.xyz -o pose.json");
  EXPECT_EQ(pose["status"], "Success");
  expectPose(pose, R, t, 0.1, 0.05);
  EXPECT_EQ(json::parse(readText(dir_ / "pose.json"))["matrix"], pose["matrix"]);
  // The registration's own precision estimate (0.02 mm noise, ~8k points: a few thousandths of a degree).
  EXPECT_GT(pose["rotation_sigma_deg"].get<double>(), 0.0);
  EXPECT_LT(pose["rotation_sigma_deg"].get<double>(), 0.05);
  EXPECT_EQ(pose["weakest_rotation_axis"].size(), 3u);
  // A given initial pose close to the answer.
  const json again = carpusJson("register cap.surface moved.xyz --init pose.json -o pose2.json");
  expectPose(again, R, t, 0.1, 0.05);
  // A non-rigid initial matrix is rejected naming the file and the row.
  writeFile("bad.json", R"({"matrix": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]})");
  const CliRun bad = carpus("register cap.surface moved.xyz --init bad.json -o x.json");
  EXPECT_EQ(bad.code, 1) << bad.err;
  EXPECT_NE(bad.err.find("bad.json"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(dir_ / "x.json"));
}

TEST_F(CliTest, RegisterARealBone) {
  const std::string real = std::string(CARPUS_SHARED_DATA_DIR) + "/manske-carpal/ControlSample1_R_Lunate_Mesh.vtk";
  if (!fs::exists(real)) GTEST_SKIP() << "real bone data not found at " << real << " (../shared/data absent)";
  carpusJson("phantom --shape lunate -o gen");
  carpusJson("fit " + quote(real) + " -g gen/generator.obj -o lun.surface -q");
  carpusJson("convert " + quote(real) + " lun.xyz");
  const Eigen::Matrix3d R = rotationAbout(Eigen::Vector3d(-0.2, 0.9, 0.4), 40.0);
  const Eigen::Vector3d t(-3.0, 10.0, 2.0);
  writeXyz(dir_ / "moved.xyz", moveAndCrop(readXyz(dir_ / "lun.xyz"), R, t, 0.02, 7));
  const json pose = carpusJson("register lun.surface moved.xyz -o pose.json");
  EXPECT_EQ(pose["status"], "Success");
  expectPose(pose, R, t, 0.1, 0.05);
}

TEST_F(CliTest, KinematicsFromMotionFiles) {
  // Two positions besides neutral: the lunate rotates 20 degrees about z through (5, 0, 0) relative to
  // the radius; in p2 the radius itself moves too (the table is relative to it).
  auto block = [](const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
    std::ostringstream os;
    os.precision(17);
    for (int r = 0; r < 3; ++r) os << R(r, 0) << '\t' << R(r, 1) << '\t' << R(r, 2) << "\r\n";
    os << t[0] << ' ' << t[1] << ' ' << t[2] << "\r\n";
    return os.str();
  };
  const Eigen::Matrix3d Rl = rotationAbout(Eigen::Vector3d::UnitZ(), 20.0);
  const Eigen::Vector3d c(5, 0, 0);
  const Eigen::Vector3d tl = c - Rl * c;
  const Eigen::Matrix3d Rr = rotationAbout(Eigen::Vector3d(1, 1, 0), 10.0);
  const Eigen::Vector3d tr(1, 2, 3);
  std::string p1, p2;
  for (int b = 0; b < 15; ++b) {
    const bool lun = b == 3, rad = b == 0;
    p1 += block(lun ? Rl : Eigen::Matrix3d::Identity(), lun ? tl : Eigen::Vector3d::Zero());
    // p2: every bone moved by the radius motion, the lunate additionally by its own.
    p2 += lun ? block(Rr * Rl, Rr * tl + tr) : block(Rr, tr);
    (void)rad;
  }
  writeFile("p1.dat", p1);
  writeFile("p2.dat", p2);
  const json j = carpusJson("kinematics p1.dat p2.dat --reference rad -o table.csv");
  EXPECT_EQ(j["rows"].get<int>(), 2 * 14);
  const std::string csv = readText(dir_ / "table.csv");
  EXPECT_EQ(csv.substr(0, csv.find('\n')),
            "position,bone,reference,angle_deg,axis_x,axis_y,axis_z,translation_mm,point_x,point_y,point_z,"
            "axis_defined,fe_deg,rud_deg,rot_deg,gimbal_lock");
  std::istringstream in(csv);
  std::string line;
  int found = 0;
  while (std::getline(in, line)) {
    if (line.find(",lun,rad,") == std::string::npos) continue;
    std::vector<std::string> f;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) f.push_back(cell);
    ASSERT_EQ(f.size(), 16u);
    EXPECT_NEAR(std::stod(f[3]), 20.0, 1e-9) << line;  // the same motion relative to the radius in p1 and p2
    EXPECT_NEAR(std::stod(f[6]), 1.0, 1e-9) << line;   // axis +z
    EXPECT_NEAR(std::stod(f[7]), 0.0, 1e-9) << line;   // no translation along it
    EXPECT_NEAR(std::stod(f[8]), 5.0, 1e-9) << line;   // through (5, 0, 0)
    EXPECT_NEAR(std::abs(std::stod(f[12])), 20.0, 1e-9) << line;  // flexion-extension about z
    ++found;
  }
  EXPECT_EQ(found, 2);
  // With the lunate's surface, the axis point moves to the plane through its centroid (normal = axis).
  carpusJson("surface " + quote(kGenerators + "cube.obj") + " -o cube.surface");
  carpusJson("kinematics p1.dat --reference rad --surface lun=cube.surface -o table2.csv");
  const std::string csv2 = readText(dir_ / "table2.csv");
  const auto at = csv2.find("p1,lun,rad,");
  ASSERT_NE(at, std::string::npos);
  std::vector<std::string> f2;
  std::stringstream ss2(csv2.substr(at, csv2.find('\n', at) - at));
  for (std::string cell; std::getline(ss2, cell, ',');) f2.push_back(cell);
  EXPECT_NEAR(std::stod(f2[8]), 5.0, 1e-9);  // still on the axis x = 5, y = 0
  EXPECT_NEAR(std::stod(f2[9]), 0.0, 1e-9);
  EXPECT_NEAR(std::stod(f2[10]), 10.0, 1e-4);  // moved along z to the plane through the cube's centroid (10, 10, 10)
  expectFailure(carpus("kinematics p1.dat --reference xyz -o t.csv"), 1, {"unknown reference bone 'xyz'"});
  writeFile("short.dat", "1 0 0\n0 1 0\n");
  expectFailure(carpus("kinematics short.dat -o t2.csv"), 1, {"short.dat"});
  EXPECT_FALSE(fs::exists(dir_ / "t2.csv"));
}

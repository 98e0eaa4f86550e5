// Interrupted runs (issue #8, item 5): a `carpus analyze` killed while it writes its outputs leaves
// no completion marker (summary.json) and no corrupt file, and the next run over the same folder
// restarts cleanly: stale temporary files removed, every output complete and equal to those of an
// uninterrupted run. The kill is injected deterministically (CARPUS_FAULT_EXIT_AT_WRITE, atomic_file.h).
#include <array>
#include <cmath>

#include "cli_run.h"

namespace fs = std::filesystem;
using carpus::test::CliFolderTest;
using carpus::test::readText;
using nlohmann::json;

namespace {

/// ASCII PLY of a UV sphere of radius r about the origin (n rings).
std::string spherePly(double r, int n) {
  const double pi = 3.14159265358979323846;
  std::vector<std::array<double, 3>> v{{0, 0, r}};
  for (int i = 1; i < n; ++i)
    for (int j = 0; j < 2 * n; ++j) {
      const double th = pi * i / n, ph = pi * j / n;
      v.push_back({r * std::sin(th) * std::cos(ph), r * std::sin(th) * std::sin(ph), r * std::cos(th)});
    }
  const int south = static_cast<int>(v.size());
  v.push_back({0, 0, -r});
  auto id = [n](int i, int j) { return 1 + (i - 1) * 2 * n + (j % (2 * n)); };
  std::vector<std::vector<int>> f;
  for (int j = 0; j < 2 * n; ++j) f.push_back({0, id(1, j), id(1, j + 1)});
  for (int i = 1; i + 1 < n; ++i)
    for (int j = 0; j < 2 * n; ++j) f.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)});
  for (int j = 0; j < 2 * n; ++j) f.push_back({south, id(n - 1, j + 1), id(n - 1, j)});
  std::ostringstream os;
  os.precision(17);
  os << "ply\nformat ascii 1.0\nelement vertex " << v.size() << "\nproperty double x\nproperty double y\n"
     << "property double z\nelement face " << f.size() << "\nproperty list uchar int vertex_indices\nend_header\n";
  for (const auto& p : v) os << p[0] << ' ' << p[1] << ' ' << p[2] << '\n';
  for (const auto& face : f) {
    os << face.size();
    for (int i : face) os << ' ' << i;
    os << '\n';
  }
  return os.str();
}

class InterruptedRun : public CliFolderTest {
 protected:
  void SetUp() override {
    CliFolderTest::SetUp();
    std::ofstream(dir_ / "a.ply") << spherePly(6, 24);
    std::ofstream(dir_ / "b.ply") << spherePly(5, 24);
    // b 1 mm and 0.5 mm from a in the two positions.
    std::ofstream(dir_ / "scene.json") << R"({"bones": {"a": {"mesh": "a.ply"}, "b": {"mesh": "b.ply"}},
      "positions": {"p0": {"poses": {"b": [[1,0,0,12],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}},
                    "p1": {"poses": {"b": [[1,0,0,11.5],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}},
      "pairs": [["a", "b"]], "thresholds_mm": [1, 2]})";
  }
  std::vector<std::string> temporaries(const std::string& folder) const {
    std::vector<std::string> found;  // names "<file>.tmp.<pid>.<n>" (atomic_file.h)
    for (const auto& e : fs::recursive_directory_iterator(dir_ / folder))
      if (e.path().filename().string().find(".tmp.") != std::string::npos) found.push_back(e.path().string());
    return found;
  }
};

TEST_F(InterruptedRun, KilledAnalyzeLeavesNoMarkerAndRerunRestartsCleanly) {
  // Reference: an uninterrupted run.
  const carpus::test::CliRun clean = carpus("analyze scene.json -o clean -q");
  ASSERT_EQ(clean.code, 0) << clean.err;
  const json reference = json::parse(readText(dir_ / "clean" / "summary.json"));
  ASSERT_EQ(reference["results"].size(), 2u);
  const std::size_t nOutputs = reference["outputs"].size();
  ASSERT_GE(nOutputs, 4u);  // results.json, results.csv, maps and pictures of both positions

  // A complete earlier run in `out`, then a run killed while writing its 3rd output file.
  ASSERT_EQ(carpus("analyze scene.json -o out -q").code, 0);
  const carpus::test::CliRun killed = carpus("analyze scene.json -o out -q", "CARPUS_FAULT_EXIT_AT_WRITE=3 ");
  EXPECT_EQ(killed.code, 86) << killed.err;
  EXPECT_FALSE(fs::exists(dir_ / "out" / "summary.json")) << "an interrupted run must not look finished";
  EXPECT_EQ(temporaries("out").size(), 1u) << "the write in progress leaves its temporary file";
  // What was committed before the kill is complete: results.json parses.
  EXPECT_NO_THROW(json::parse(readText(dir_ / "out" / "results.json")));

  // The rerun completes: no temporary left, every output present, results equal to the clean run.
  const carpus::test::CliRun rerun = carpus("analyze scene.json -o out -q");
  ASSERT_EQ(rerun.code, 0) << rerun.err;
  EXPECT_TRUE(temporaries("out").empty());
  const json summary = json::parse(readText(dir_ / "out" / "summary.json"));
  ASSERT_EQ(summary["outputs"].size(), nOutputs);
  for (const auto& f : summary["outputs"]) EXPECT_TRUE(fs::is_regular_file(dir_ / "out" / f.get<std::string>())) << f;
  EXPECT_EQ(summary["results"], reference["results"]);
  EXPECT_EQ(readText(dir_ / "out" / "results.csv"), readText(dir_ / "clean" / "results.csv"));
}

}  // namespace

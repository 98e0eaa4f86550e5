// Cohort layer: a small phantom cohort run end to end (tables checked against each subject's
// results.json and against statistics computed here), thread-count independence (byte-identical
// tables), failures recorded per subject, resumability (skip, redo after an interruption or a
// changed input), scene-file subjects from a CSV cohort, and bad cohort descriptions.
#include <gtest/gtest.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "carpus/cohort/cohort.h"
#include "carpus/fit/wrist_phantom.h"
#include "carpus/surface/error.h"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace carpus;
using namespace carpus::cohort;

namespace {

std::string readText(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void writeText(const fs::path& p, const std::string& text) {
  std::ofstream out(p, std::ios::binary);
  out << text;
}

std::vector<std::vector<std::string>> readCsv(const fs::path& p) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(readText(p));
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::string cell;
    std::istringstream ls(line);
    while (std::getline(ls, cell, ',')) cells.push_back(cell);
    if (!line.empty() && line.back() == ',') cells.emplace_back();
    rows.push_back(cells);
  }
  return rows;
}

fs::path makeTempDir(const std::string& name) {
  std::string pattern = (fs::temp_directory_path() / ("carpus-cohort-" + name + "-XXXXXX")).string();
  if (!::mkdtemp(pattern.data())) throw std::runtime_error("mkdtemp failed");
  return pattern;
}

// The small cohort of these tests: cheap fits and sampling (ASan runs the suite too).
PhantomCohortOptions smallCohort(int subjects) {
  PhantomCohortOptions o;
  o.subjects = subjects;
  o.bones = {"lun", "cap", "sca"};
  o.positions = {"neutral", "flex20"};
  o.spacingMm = 0.5;
  o.sliceMm = 1.5;
  o.fitLevels = 2;
  o.resolution = 4;
  o.seed = 5;
  return o;
}

RunOptions quiet(int threads) {
  RunOptions o;
  o.threads = threads;
  return o;
}

int countStatus(const CohortSummary& s, SubjectStatus status) {
  return static_cast<int>(std::count_if(s.subjects.begin(), s.subjects.end(),
                                        [&](const SubjectResult& r) { return r.status == status; }));
}

// One phantom cohort, run once with 2 threads; shared by the tests that only read its outputs.
class CohortRun : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(makeTempDir("run"));
    cohortFile_ = new std::string(writePhantomCohort((*root_ / "in").string(), smallCohort(4)));
    cohort_ = new Cohort(readCohort(*cohortFile_));
    summary_ = new CohortSummary(runCohort(*cohort_, (*root_ / "out2").string(), quiet(2)));
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(*root_, ec);
    delete summary_;
    delete cohort_;
    delete cohortFile_;
    delete root_;
  }
  static fs::path out() { return *root_ / "out2"; }
  static fs::path* root_;
  static std::string* cohortFile_;
  static Cohort* cohort_;
  static CohortSummary* summary_;
};
fs::path* CohortRun::root_ = nullptr;
std::string* CohortRun::cohortFile_ = nullptr;
Cohort* CohortRun::cohort_ = nullptr;
CohortSummary* CohortRun::summary_ = nullptr;

TEST_F(CohortRun, EverySubjectDoneAndTablesMatchTheSubjectsResults) {
  ASSERT_EQ(summary_->subjects.size(), 4u);
  for (const auto& r : summary_->subjects) EXPECT_EQ(r.status, SubjectStatus::Done) << r.id << ": " << r.error;
  EXPECT_EQ(summary_->done, 4);
  // The phantom's articulations among sca, lun, cap: sca-lun, sca-cap, lun-cap.
  ASSERT_EQ(cohort_->pairs.size(), 3u);
  const auto rows = readCsv(out() / "cohort_results.csv");
  ASSERT_FALSE(rows.empty());
  const std::vector<std::string> header = rows[0];
  EXPECT_EQ(header[0], "subject");
  EXPECT_EQ(header[4], "min_distance_mm");
  ASSERT_EQ(rows.size(), 1u + 4 * 2 * 3);  // subjects x positions x pairs
  const auto col = [&](const std::string& name) {
    return static_cast<std::size_t>(std::find(header.begin(), header.end(), name) - header.begin());
  };
  ASSERT_LT(col("area_2_mm2"), header.size());
  std::map<std::string, json> results;
  for (const auto& r : summary_->subjects)
    results[r.id] = json::parse(readText(fs::path(r.folder) / "results.json"));
  for (std::size_t i = 1; i < rows.size(); ++i) {
    const auto& row = rows[i];
    ASSERT_EQ(row.size(), header.size());
    const double d = std::stod(row[4]);
    EXPECT_TRUE(std::isfinite(d));
    EXPECT_GT(d, -0.5) << "bones interpenetrate badly: " << row[0] << " " << row[1] << " " << row[2] << "-" << row[3];
    EXPECT_LT(d, 4.0);
    bool found = false;
    for (const auto& e : results[row[0]]["results"])
      if (e["position"] == row[1] && e["pair"][0] == row[2] && e["pair"][1] == row[3]) {
        found = true;
        EXPECT_EQ(d, e["min_distance_mm"].get<double>());  // shortest round-trip text
        EXPECT_EQ(std::stod(row[col("area_2_mm2")]), e["contacts"][1]["area_mm2"].get<double>());
      }
    EXPECT_TRUE(found) << row[0] << " " << row[1];
  }

  // cohort_summary.csv against statistics computed here from the rows.
  const auto sum = readCsv(out() / "cohort_summary.csv");
  ASSERT_EQ(sum[0], (std::vector<std::string>{"position", "bone_a", "bone_b", "measure", "n", "mean", "sd", "min", "max"}));
  int checked = 0;
  for (std::size_t i = 1; i < sum.size(); ++i) {
    const auto& s = sum[i];
    if (s[3] != "min_distance_mm" && s[3] != "area_1_mm2") continue;
    std::vector<double> v;
    for (std::size_t k = 1; k < rows.size(); ++k)
      if (rows[k][1] == s[0] && rows[k][2] == s[1] && rows[k][3] == s[2] && !rows[k][col(s[3])].empty())
        v.push_back(std::stod(rows[k][col(s[3])]));
    ASSERT_EQ(std::stoi(s[4]), static_cast<int>(v.size()));
    double mean = 0;
    for (double x : v) mean += x;
    mean /= static_cast<double>(v.size());
    double ss = 0;
    for (double x : v) ss += (x - mean) * (x - mean);
    const double sd = std::sqrt(ss / static_cast<double>(v.size() - 1));
    EXPECT_NEAR(std::stod(s[5]), mean, 1e-12 * std::max(1.0, std::abs(mean))) << s[0] << " " << s[3];
    EXPECT_NEAR(std::stod(s[6]), sd, 1e-12 * std::max(1.0, sd)) << s[0] << " " << s[3];
    EXPECT_EQ(std::stod(s[7]), *std::min_element(v.begin(), v.end()));
    EXPECT_EQ(std::stod(s[8]), *std::max_element(v.begin(), v.end()));
    if (s[3] == "min_distance_mm") EXPECT_GT(sd, 0.0) << "subjects differ in shape, so their joint spaces differ";
    ++checked;
  }
  EXPECT_EQ(checked, 2 * 3 * 2);  // positions x pairs x the two measures checked

  // cohort.json: every subject ok, no timing anywhere.
  const json cj = json::parse(readText(out() / "cohort.json"));
  EXPECT_EQ(cj["counts"]["ok"], 4);
  for (const auto& s : cj["subjects"]) EXPECT_EQ(s["status"], "ok");
  EXPECT_EQ(readText(out() / "cohort.json").find("seconds"), std::string::npos);
  EXPECT_TRUE(fs::exists(out() / "report.html"));
  for (const auto& r : summary_->subjects) {
    EXPECT_TRUE(fs::exists(fs::path(r.folder) / "status.json"));
    EXPECT_TRUE(fs::exists(fs::path(r.folder) / "lun.surface"));
    EXPECT_TRUE(fs::exists(fs::path(r.folder) / "fit_lun.json"));
    EXPECT_TRUE(fs::exists(fs::path(r.folder) / "scene.json"));
    EXPECT_FALSE(fs::exists(fs::path(r.folder).string() + ".partial"));
  }
}

TEST_F(CohortRun, ShapeStatisticsPerBoneType) {
  // Every bone type has 4 subjects fitted with the cohort's generator: a model each.
  EXPECT_EQ(summary_->shapeTypes, (std::vector<std::string>{"lun", "cap", "sca"})) << ::testing::PrintToString(summary_->notes);
  for (const std::string& type : summary_->shapeTypes) {
    EXPECT_TRUE(fs::exists(out() / "shape" / type / "mean.surface")) << type;
    EXPECT_TRUE(fs::exists(out() / "shape" / type / "modes.csv")) << type;
  }
  const json cj = json::parse(readText(out() / "cohort.json"));
  ASSERT_EQ(cj["shape"].size(), 3u);
  for (const auto& s : cj["shape"]) {
    EXPECT_EQ(s["subjects"].size(), 4u);
    ASSERT_TRUE(s.contains("modes")) << s.dump();
    // Two stretch modes drawn per type: the first two explain most of the variance
    // (the rest is fit noise: coarse fits of sparse points).
    ASSERT_GE(s["modes"].size(), 2u);
    EXPECT_GT(s["modes"][1]["cumulative"].get<double>(), 0.8) << s.dump();
  }
}

TEST_F(CohortRun, ThreadCountDoesNotChangeAnyTable) {
  const fs::path out1 = *root_ / "out1";
  const CohortSummary s1 = runCohort(*cohort_, out1.string(), quiet(1));
  EXPECT_EQ(s1.done, 4);
  for (const char* f : {"cohort_results.csv", "cohort_summary.csv", "cohort.json", "report.html"})
    EXPECT_EQ(readText(out1 / f), readText(out() / f)) << f;
  for (const auto& r : s1.subjects)
    EXPECT_EQ(readText(out1 / "subjects" / r.id / "results.csv"), readText(out() / "subjects" / r.id / "results.csv"));
}

TEST_F(CohortRun, RerunSkipsFinishedAndRedoesOnlyInterruptedOrChangedSubjects) {
  // A copy of inputs and outputs (the fingerprint holds contents, not paths, so the copy is finished).
  const fs::path dir = *root_ / "resume";
  fs::create_directories(dir);
  fs::copy(*root_ / "in", dir / "in", fs::copy_options::recursive);
  fs::copy(out(), dir / "out", fs::copy_options::recursive);
  const Cohort c = readCohort((dir / "in" / "cohort.json").string());
  const std::string o = (dir / "out").string();
  auto mtime = [&](const std::string& id) { return fs::last_write_time(dir / "out" / "subjects" / id / "results.json"); };
  std::map<std::string, fs::file_time_type> before;
  for (const auto& s : c.subjects) before[s.id] = mtime(s.id);

  CohortSummary s = runCohort(c, o, quiet(2));
  EXPECT_EQ(countStatus(s, SubjectStatus::Skipped), 4);
  EXPECT_EQ(s.skipped, 4);
  for (const auto& r : s.subjects) EXPECT_EQ(r.seconds, 0.0);
  for (const auto& sub : c.subjects) EXPECT_EQ(mtime(sub.id), before[sub.id]) << sub.id << " was recomputed";
  // The tables of a rerun equal those of the first run.
  for (const char* f : {"cohort_results.csv", "cohort_summary.csv", "cohort.json"})
    EXPECT_EQ(readText(dir / "out" / f), readText(out() / f)) << f;

  // Interrupted: s02 lost its status.json; s03 only got as far as its .partial folder.
  fs::remove(dir / "out" / "subjects" / "s02" / "status.json");
  fs::rename(dir / "out" / "subjects" / "s03", dir / "out" / "subjects" / "s03.partial");
  fs::remove(dir / "out" / "subjects" / "s03.partial" / "status.json");
  s = runCohort(c, o, quiet(2));
  std::map<std::string, SubjectStatus> st;
  for (const auto& r : s.subjects) st[r.id] = r.status;
  EXPECT_EQ(st["s01"], SubjectStatus::Skipped);
  EXPECT_EQ(st["s02"], SubjectStatus::Done);
  EXPECT_EQ(st["s03"], SubjectStatus::Done);
  EXPECT_EQ(st["s04"], SubjectStatus::Skipped);
  EXPECT_EQ(mtime("s01"), before["s01"]);
  EXPECT_FALSE(fs::exists(dir / "out" / "subjects" / "s03.partial"));
  EXPECT_EQ(readText(dir / "out" / "subjects" / "s03" / "results.csv"), readText(out() / "subjects" / "s03" / "results.csv"));

  // A changed input: s04's lunate points lose their last point -> only s04 is redone.
  {
    const fs::path cloud = dir / "in" / "s04" / "lun.xyz";
    std::string text = readText(cloud);
    text.pop_back();
    text.erase(text.rfind('\n') + 1);
    writeText(cloud, text);
  }
  s = runCohort(c, o, quiet(2));
  for (const auto& r : s.subjects) st[r.id] = r.status;
  EXPECT_EQ(st["s01"], SubjectStatus::Skipped);
  EXPECT_EQ(st["s02"], SubjectStatus::Skipped);
  EXPECT_EQ(st["s03"], SubjectStatus::Skipped);
  EXPECT_EQ(st["s04"], SubjectStatus::Done);
  // force: runSubject redoes a finished subject.
  RunOptions force = quiet(1);
  force.force = true;
  EXPECT_EQ(runSubject(c, 0, o, force).status, SubjectStatus::Done);
}

TEST_F(CohortRun, SceneFileSubjectsFromACsvCohortGiveTheSameResults) {
  // The scene each phantom subject analysed, as scene-file subjects (no fit: the surfaces are read).
  const fs::path dir = *root_ / "csv";
  fs::create_directories(dir);
  std::string csv = "# scene-file subjects\nsubject,scene\n";
  for (const char* id : {"s01", "s02"}) csv += std::string("x") + id + "," + (out() / "subjects" / id / "scene.json").string() + "\n";
  writeText(dir / "cohort.csv", csv);
  const Cohort c = readCohort((dir / "cohort.csv").string());
  ASSERT_EQ(c.subjects.size(), 2u);
  EXPECT_EQ(c.subjects[0].id, "xs01");
  const CohortSummary s = runCohort(c, (dir / "out").string(), quiet(2));
  ASSERT_EQ(s.done, 2) << s.subjects[0].error;
  for (const char* id : {"s01", "s02"})
    EXPECT_EQ(readText(dir / "out" / "subjects" / (std::string("x") + id) / "results.csv"),
              readText(out() / "subjects" / id / "results.csv"));
  // Two subjects per type: no shape model, with a note saying why.
  EXPECT_TRUE(s.shapeTypes.empty());
  ASSERT_FALSE(s.notes.empty());
  EXPECT_NE(s.notes[0].find("at least 3"), std::string::npos) << s.notes[0];
}

TEST(Cohort, BrokenOrMissingFilesFailTheirSubjectOnly) {
  const fs::path dir = makeTempDir("broken");
  PhantomCohortOptions o = smallCohort(3);
  o.bones = {"lun", "cap"};
  o.brokenSubjects = {1};
  const std::string file = writePhantomCohort((dir / "in").string(), o);
  fs::remove(dir / "in" / "s03" / "cap.xyz");
  const Cohort c = readCohort(file);  // does not open the subjects' files
  const std::string out = (dir / "out").string();
  CohortSummary s = runCohort(c, out, quiet(2));
  ASSERT_EQ(s.subjects.size(), 3u);
  EXPECT_EQ(s.subjects[0].status, SubjectStatus::Done) << s.subjects[0].error;
  EXPECT_EQ(s.subjects[1].status, SubjectStatus::Failed);
  EXPECT_NE(s.subjects[1].error.find("s02/lun.xyz"), std::string::npos) << s.subjects[1].error;
  EXPECT_NE(s.subjects[1].error.find("line 3"), std::string::npos) << s.subjects[1].error;
  EXPECT_EQ(s.subjects[2].status, SubjectStatus::Failed);
  EXPECT_NE(s.subjects[2].error.find("s03/cap.xyz"), std::string::npos) << s.subjects[2].error;
  EXPECT_EQ(s.done, 1);
  EXPECT_EQ(s.failed, 2);
  for (const char* id : {"s02", "s03"}) {
    const fs::path f = dir / "out" / "subjects" / (std::string(id) + ".failed.json");
    ASSERT_TRUE(fs::exists(f)) << id;
    EXPECT_EQ(json::parse(readText(f))["error"], s.subjects[id[2] - '1'].error);
    EXPECT_FALSE(fs::exists(dir / "out" / "subjects" / id));
    EXPECT_FALSE(fs::exists(dir / "out" / "subjects" / (std::string(id) + ".partial")));
  }
  const auto rows = readCsv(dir / "out" / "cohort_results.csv");
  ASSERT_EQ(rows.size(), 1u + 2 * 1);  // s01 only: 2 positions x lun-cap
  for (std::size_t i = 1; i < rows.size(); ++i) EXPECT_EQ(rows[i][0], "s01");
  const json cj = json::parse(readText(dir / "out" / "cohort.json"));
  EXPECT_EQ(cj["subjects"][1]["status"], "failed");
  EXPECT_EQ(cj["subjects"][1]["error"], s.subjects[1].error);
  EXPECT_EQ(cj["counts"]["failed"], 2);

  // Fixed inputs: the failed subjects are retried, the finished one skipped.
  fs::copy_file(dir / "in" / "s01" / "lun.xyz", dir / "in" / "s02" / "lun.xyz", fs::copy_options::overwrite_existing);
  fs::copy_file(dir / "in" / "s01" / "cap.xyz", dir / "in" / "s03" / "cap.xyz");
  s = runCohort(c, out, quiet(2));
  EXPECT_EQ(s.subjects[0].status, SubjectStatus::Skipped);
  EXPECT_EQ(s.subjects[1].status, SubjectStatus::Done) << s.subjects[1].error;
  EXPECT_EQ(s.subjects[2].status, SubjectStatus::Done) << s.subjects[2].error;
  EXPECT_FALSE(fs::exists(dir / "out" / "subjects" / "s02.failed.json"));
  // summarizeCohort alone reads every state from the folder.
  const CohortSummary again = summarizeCohort(c, out, {});
  EXPECT_EQ(again.skipped, 3);
  EXPECT_EQ(again.failed, 0);
  std::error_code ec;
  fs::remove_all(dir, ec);
}

// Bad cohort descriptions: InvalidInput naming the file and the place.
class BadCohort : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = makeTempDir("bad"); }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  std::string error(const std::string& name, const std::string& text) const {
    writeText(dir_ / name, text);
    try {
      readCohort((dir_ / name).string());
    } catch (const InvalidInput& e) {
      return e.what();
    }
    return "no error";
  }
  fs::path dir_;
};

void expectHas(const std::string& message, const std::vector<std::string>& parts) {
  for (const auto& p : parts) EXPECT_NE(message.find(p), std::string::npos) << "'" << p << "' not in: " << message;
}

TEST_F(BadCohort, JsonErrorsNameTheFileAndThePlace) {
  const std::string subject = R"({"id": "s01", "bones": {"lun": {"points": "l.xyz"}}, "positions": {"n": ""}})";
  expectHas(error("a.json", "{\"subjects\": [}"), {"a.json", "invalid JSON at byte"});
  expectHas(error("b.json", R"({"subjects": [{"id": "s01", "scene": "x.json"}], "treshold": 1})"),
            {"b.json", "key 'treshold'", "unknown key"});
  expectHas(error("c.json", R"({"subjects": [{"id": "s01", "scene": "x.json"}, {"id": "s01", "scene": "y.json"}]})"),
            {"c.json", "subjects[1]", "'s01' appears twice"});
  expectHas(error("d.json", R"({"subjects": [{"id": "s 01", "scene": "x.json"}]})"), {"d.json", "subjects[0]", "'s 01'"});
  expectHas(error("e.json", R"({"subjects": [{"id": "s01", "bones": {"lun": {"points": "l.xyz", "mesh": "l.ply"}},
             "positions": {"n": ""}}], "generators": {"lun": "g.obj"}})"),
            {"e.json", "subjects[0] ('s01').bones.lun", "exactly one of", "found 2"});
  expectHas(error("f.json", R"({"subjects": [)" + subject + "]}"), {"f.json", "bones.lun", "need a generator"});
  expectHas(error("g.json", R"({"subjects": [)" + subject + R"(], "generators": {"lun": "g.obj"}, "pairs": [["lun", "cap"]]})"),
            {"g.json", "pairs[0]", "'cap'"});
  expectHas(error("h.json", R"({"subjects": [{"id": "s01", "scene": "x.json", "bones": {}}]})"), {"h.json", "either"});
  expectHas(error("i.json", R"({"subjects": [{"id": "s01", "scene": "x.json"}], "thresholds_mm": [1, 9]})"),
            {"i.json", "thresholds_mm[1]"});
  expectHas(error("j.json", R"({"subjects": []})"), {"j.json", "subjects"});
  expectHas(error("k.json", R"({"subjects": [{"id": "s01", "scene": "x.json", "sceen": 1}]})"),
            {"k.json", "subjects[0] ('s01').sceen", "unknown key"});
  expectHas(error("l.txt", "subject,scene\n"), {"l.txt", ".json or .csv"});
  try {
    readCohort((dir_ / "missing.json").string());
    FAIL();
  } catch (const InvalidInput& e) {
    expectHas(e.what(), {"missing.json", "cannot open"});
  }
}

TEST_F(BadCohort, CsvErrorsNameTheLineAndColumn) {
  expectHas(error("a.csv", "id,scene\ns01,x.json\n"), {"a.csv", "line 1", "'subject'"});
  expectHas(error("b.csv", "subject,scene,colour\ns01,x.json,red\n"), {"b.csv", "line 1, column 3", "'colour'"});
  expectHas(error("c.csv", "subject,scene\ns01,x.json,extra\n"), {"c.csv", "line 2", "3 fields"});
  expectHas(error("d.csv", "subject,scene\ns01,x.json\ns01,y.json\n"), {"d.csv", "line 3", "appears twice"});
  expectHas(error("e.csv", "subject,points:lun,mesh:lun,position:n\ns01,l.xyz,l.ply,\n"), {"e.csv", "line 2", "exactly one of"});
  // A valid raw-input CSV: bones, generator and positions (empty cell: the reference position).
  writeText(dir_ / "ok.csv",
            "subject,points:lun,generator:lun,mesh:cap,position:neutral,position:flex\n"
            "s01,s01/lun.xyz,g.obj,s01/cap.ply,,s01/Motion01.dat\n");
  const Cohort c = readCohort((dir_ / "ok.csv").string());
  ASSERT_EQ(c.subjects.size(), 1u);
  const SubjectInput& s = c.subjects[0];
  ASSERT_EQ(s.bones.size(), 2u);
  EXPECT_EQ(s.bones[0].points, (dir_ / "s01" / "lun.xyz").string());
  EXPECT_EQ(s.bones[0].generator, (dir_ / "g.obj").string());
  EXPECT_EQ(s.bones[0].type, "lun");
  EXPECT_EQ(s.bones[1].mesh, (dir_ / "s01" / "cap.ply").string());
  ASSERT_EQ(s.positions.size(), 2u);
  EXPECT_EQ(s.positions[0], (std::pair<std::string, std::string>{"neutral", ""}));
  EXPECT_EQ(s.positions[1].second, (dir_ / "s01" / "Motion01.dat").string());
  EXPECT_TRUE(c.autoPairs);
}

TEST(Cohort, PhantomCohortStretchesEachSubjectsBonesByItsScores) {
  const fs::path dir = makeTempDir("phantom");
  PhantomCohortOptions o;
  o.subjects = 3;
  o.bones = {"lun"};
  o.positions = {"neutral", "ext20"};
  o.spacingMm = 1.0;
  o.sliceMm = 2.0;
  const Cohort c = readCohort(writePhantomCohort(dir.string(), o));
  ASSERT_EQ(c.subjects.size(), 3u);
  EXPECT_EQ(c.subjects[1].id, "s02");
  EXPECT_TRUE(c.autoPairs);  // one bone: no articulation among the chosen bones
  EXPECT_EQ(c.subjects[0].positions[0].second, "");
  EXPECT_TRUE(fs::exists(c.subjects[0].positions[1].second));
  const auto truth = readCsv(dir / "truth.csv");
  ASSERT_EQ(truth.size(), 4u);
  EXPECT_EQ(truth[0], (std::vector<std::string>{"subject", "bone", "score_x", "score_z", "stretch_x", "stretch_z"}));
  // The option behind it: extra proportions multiply the bone's nominal axis scales.
  const double sx = std::stod(truth[2][4]), sz = std::stod(truth[2][5]);
  EXPECT_NEAR(sx, 1 + 0.06 * std::stod(truth[2][2]), 1e-15);
  EXPECT_LE(std::abs(std::stod(truth[2][2])), 2.0);
  fit::WristPhantomOptions wo;
  fit::ShapeVariation v;
  v.proportions = Eigen::Vector3d(sx, 1, sz);
  wo.boneVariations = {{"lunate", v}};
  const fit::WristPhantom nominal = fit::makeWristPhantom({}), varied = fit::makeWristPhantom(wo);
  const int lun = nominal.boneIndex("lunate");
  const Eigen::Vector3d ratio = varied.bones[lun].shape.axisScales().cwiseQuotient(nominal.bones[lun].shape.axisScales());
  EXPECT_NEAR(ratio.x(), sx, 1e-14);
  EXPECT_NEAR(ratio.y(), 1.0, 1e-14);
  EXPECT_NEAR(ratio.z(), sz, 1e-14);
  for (int b = 0; b < nominal.nBones(); ++b)
    if (b != lun) EXPECT_EQ(varied.bones[b].shape.axisScales(), nominal.bones[b].shape.axisScales());
  wo.boneVariations = {{"lunatum", v}};
  EXPECT_THROW(fit::makeWristPhantom(wo), InvalidInput);
  std::error_code ec;
  fs::remove_all(dir, ec);
}

}  // namespace

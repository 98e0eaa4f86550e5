// `carpus phantom-cohort` and `carpus cohort` end to end: a small phantom cohort with one broken
// subject (exit 4, the others done, the tables written), a rerun (finished subjects skipped, the
// failed one retried), bad cohort input (exit 1 before any work) and wrong command lines (exit 2).
#include <filesystem>
#include <string>

#include "cli_run.h"

namespace fs = std::filesystem;
using carpus::test::CliRun;
using carpus::test::readText;
using nlohmann::json;

namespace {

using CohortCli = carpus::test::CliFolderTest;

TEST_F(CohortCli, PhantomCohortWithABrokenSubject) {
  CliRun r = carpus("phantom-cohort -o in --subjects 3 --bones lun,cap --positions neutral,flex20 --spacing-mm 0.5 "
                    "--fit-levels 2 -r 4 --broken 2");
  ASSERT_EQ(r.code, 0) << r.err;
  const json made = json::parse(r.out);
  EXPECT_EQ(made["subjects"], 3);
  ASSERT_TRUE(fs::exists(dir_ / "in" / "cohort.json"));
  EXPECT_TRUE(fs::exists(dir_ / "in" / "truth.csv"));
  EXPECT_TRUE(fs::exists(dir_ / "in" / "motion" / "Motion_flex20.dat"));

  r = carpus("cohort in/cohort.json -o out --threads 2");
  ASSERT_EQ(r.code, 4) << r.err;  // some subjects failed; the summary is written
  json s = json::parse(r.out);
  EXPECT_EQ(s["done"], 2);
  EXPECT_EQ(s["skipped"], 0);
  EXPECT_EQ(s["failed"], 1);
  ASSERT_EQ(s["failures"].size(), 1u);
  EXPECT_EQ(s["failures"][0]["id"], "s02");
  EXPECT_NE(s["failures"][0]["error"].get<std::string>().find("s02/lun.xyz"), std::string::npos);
  EXPECT_GT(s["subjects_per_minute"].get<double>(), 0.0);
  // One progress line per subject and a summary line.
  EXPECT_NE(r.err.find("s01 done in"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("s02 failed: "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("3 subjects: 2 done, 0 skipped, 1 failed"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("subjects per minute"), std::string::npos) << r.err;
  for (const char* f : {"cohort_results.csv", "cohort_summary.csv", "cohort.json", "report.html"})
    EXPECT_TRUE(fs::exists(dir_ / "out" / f)) << f;
  EXPECT_TRUE(fs::exists(dir_ / "out" / "subjects" / "s02.failed.json"));
  const std::string results = readText(dir_ / "out" / "cohort_results.csv");

  // Rerun: the finished subjects are skipped, the broken one is retried (and fails again).
  r = carpus("cohort in/cohort.json -o out -q");
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_EQ(r.err, "");  // -q: no progress lines
  s = json::parse(r.out);
  EXPECT_EQ(s["skipped"], 2);
  EXPECT_EQ(s["failed"], 1);
  EXPECT_EQ(readText(dir_ / "out" / "cohort_results.csv"), results);

  // Repaired input: exit 0, only s02 computed.
  fs::copy_file(dir_ / "in" / "s01" / "lun.xyz", dir_ / "in" / "s02" / "lun.xyz", fs::copy_options::overwrite_existing);
  r = carpus("cohort in/cohort.json -o out");
  EXPECT_EQ(r.code, 0) << r.err;
  s = json::parse(r.out);
  EXPECT_EQ(s["done"], 1);
  EXPECT_EQ(s["skipped"], 2);
  EXPECT_FALSE(fs::exists(dir_ / "out" / "subjects" / "s02.failed.json"));
}

TEST_F(CohortCli, BadCohortInputExitsOneBeforeAnyWork) {
  {
    std::ofstream(dir_ / "bad.json") << R"({"subjects": [{"id": "a/b", "scene": "x.json"}]})";
  }
  CliRun r = carpus("cohort bad.json -o out");
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(r.err.rfind("carpus: error: bad.json: subjects[0]", 0), 0u) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "out"));
  r = carpus("cohort missing.json -o out");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("missing.json"), std::string::npos);
  r = carpus("cohort bad.json");  // no -o
  EXPECT_EQ(r.code, 2);
  r = carpus("cohort bad.json -o out --threads -1");
  EXPECT_EQ(r.code, 2);
  r = carpus("phantom-cohort -o p --bones lun,hamatum");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("unknown bone 'hamatum'"), std::string::npos) << r.err;
}

}  // namespace

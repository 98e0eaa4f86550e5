// The bad-input matrix of docs/reliability.md for pose inputs: carpus JSON, CSV and wrist-database
// Motion files fed empty, truncated, NaN/inf, overflowing, non-rigid (scaled, sheared, reflected,
// wrong last row) and incomplete data, plus unknown bones and positions in lookups. Each case
// expects the exact message quoted in the docs. Also the inputs the fuzzers found
// (fuzz/regressions/pose_json, pose_csv, motion).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "carpus/kinematics/pose_io.h"
#include "carpus/surface/error.h"
#include "test_util.h"

namespace fs = std::filesystem;
namespace ck = carpus::kinematics;

using carpus::test::errorOf;
using carpus::test::readText;

namespace {


std::string json(const std::string& matrix) {
  return R"({"format": "carpus-poses", "version": 1, "units": "mm", "reference": "neutral", "poses": {"lun": {"p1": )" +
         matrix + "}}}";
}
const std::string kIdentityRows = "[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]";

const std::string kCsvHeader = "position,bone,m00,m01,m02,m03,m10,m11,m12,m13,m20,m21,m22,m23\n";

std::string csvError(const std::string& content) {
  return errorOf([&] {
    std::istringstream in(content);
    ck::parsePosesCsv(in, "poses.csv");
  });
}

std::string motionError(const std::string& content) {
  return errorOf([&] {
    std::istringstream in(content);
    ck::parseMotionFile(in, "Motion01.dat");
  });
}

std::string repeat(const std::string& s, int n) {
  std::string r;
  for (int i = 0; i < n; ++i) r += s;
  return r;
}
const std::string kBlock = "1 0 0\n0 1 0\n0 0 1\n0 0 0\n";


}  // namespace

TEST(BadPoseInput, Json) {
  auto error = [](const std::string& text) { return errorOf([&] { ck::parsePosesJson(text, "poses.json"); }); };
  EXPECT_THAT(error(""), testing::StartsWith("poses.json: invalid JSON: [json.exception.parse_error.101]"));
  EXPECT_THAT(error(json(kIdentityRows).substr(0, 60)), testing::StartsWith("poses.json: invalid JSON: "));
  EXPECT_THAT(error(json("[[NaN, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]")),
              testing::StartsWith("poses.json: invalid JSON: "));  // JSON has no NaN literal
  // A number beyond double range: nlohmann's out_of_range, reported like a syntax error (was a
  // bare "[json.exception.out_of_range.406] number overflow" without the file before).
  EXPECT_EQ(error(json("[[1, 0, 0, 1e400], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]")),
            "poses.json: invalid JSON: [json.exception.out_of_range.406] number overflow parsing '1e400'");
  EXPECT_EQ(error(json("[[\"nan\", 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]")),
            "poses.json: bone lun, position p1: row 1: expected 4 numbers, found \"nan\"");
  EXPECT_EQ(error(json("[[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]")),
            "poses.json: bone lun, position p1: rotation is not orthonormal: row 1 has squared length 4 "
            "(max |R R^T - I| = 3 > tolerance 9.9999999999999995e-07)");
  EXPECT_EQ(error(json("[[1, 0.1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]")),
            "poses.json: bone lun, position p1: rotation is not orthonormal: rows 1 and 2 have dot product "
            "0.10000000000000001 (max |R R^T - I| = 0.10000000000000001 > tolerance 9.9999999999999995e-07)");
  EXPECT_EQ(error(json("[[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]")),
            "poses.json: bone lun, position p1: rotation has determinant -1 (expected 1 within "
            "9.9999999999999995e-07; the matrix is a reflection)");
  EXPECT_EQ(error(json("[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]")),
            "poses.json: bone lun, position p1: row 4 is (0 0 1 1), expected (0 0 0 1)");
  EXPECT_EQ(error(json("[[1, 0, 0, \"x\"], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]")),
            "poses.json: bone lun, position p1: row 1: expected 4 numbers, found \"x\"");
  EXPECT_EQ(error(R"({"format": "carpus-poses"})"), "poses.json: missing \"poses\"");
  EXPECT_EQ(error("[1, 2, 3]"), "poses.json: the top level must be a JSON object");
  EXPECT_EQ(error(R"({"poses": {"": {"p1": )" + kIdentityRows + "}}}"), "poses.json: \"poses\" has an empty bone name");
  EXPECT_EQ(error(R"({"bones": ["rad"], "poses": {"lun": {"p1": )" + kIdentityRows + "}}}"),
            "poses.json: bone 'lun' in \"poses\" is not listed in \"bones\" (rad)");
  // 3 rows are accepted (the last row 0 0 0 1 implied).
  EXPECT_EQ(error(json("[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]")), "");
}

TEST(BadPoseInput, Csv) {
  EXPECT_EQ(csvError(""), "poses.csv: no header line \"position,bone,m00,m01,m02,m03,m10,m11,m12,m13,m20,m21,m22,m23\" (empty file?)");
  EXPECT_EQ(csvError("position,bone,x\n"),
            "poses.csv: line 1: expected the header \"position,bone,m00,m01,m02,m03,m10,m11,m12,m13,m20,m21,m22,m23\"");
  EXPECT_EQ(csvError(kCsvHeader + "p1,lun,1,0,0,0,0,1,0,0,0,0\n"),
            "poses.csv: line 2: expected 14 fields (position, bone, 12 numbers), found 12");
  EXPECT_EQ(csvError(kCsvHeader + "p1,lun,1,0,0,0,0,1,0,0,0,0,1,0,5\n"),
            "poses.csv: line 2: expected 14 fields (position, bone, 12 numbers), found 15");
  EXPECT_EQ(csvError(kCsvHeader + "p1,lun,nan,0,0,0,0,1,0,0,0,0,1,0\n"),
            "poses.csv: line 2 (bone lun, position p1): row 1, column 1 is nan (expected a finite number)");
  EXPECT_EQ(csvError(kCsvHeader + "p1,lun,1,0,0,inf,0,1,0,0,0,0,1,0\n"),
            "poses.csv: line 2 (bone lun, position p1): row 1, column 4 is inf (expected a finite number)");
  EXPECT_EQ(csvError(kCsvHeader + "p1,lun,1,0,0,abc,0,1,0,0,0,0,1,0\n"), "poses.csv: line 2: field m03 is 'abc', not a number");
  EXPECT_EQ(csvError(kCsvHeader + "p1,lun,2,0,0,0,0,2,0,0,0,0,2,0\n"),
            "poses.csv: line 2 (bone lun, position p1): rotation is not orthonormal: row 1 has squared length 4 "
            "(max |R R^T - I| = 3 > tolerance 9.9999999999999995e-07)");
  EXPECT_EQ(csvError(kCsvHeader + "p1,lun,1,0,0,0,0,1,0,0,0,0,1,0\np1,lun,1,0,0,0,0,1,0,0,0,0,1,0\n"),
            "poses.csv: line 3: second pose of bone lun in position p1 (first on line 2)");
  EXPECT_EQ(csvError(kCsvHeader + ",lun,1,0,0,0,0,1,0,0,0,0,1,0\n"), "poses.csv: line 2: empty position name");
}

TEST(BadPoseInput, MotionFiles) {
  const std::string bones =
      "(expected 60 lines: 15 blocks of 4 lines, bones rad, uln, sca, lun, trq, pis, tpd, tpm, cap, ham, mc1, mc2, "
      "mc3, mc4, mc5)";
  EXPECT_EQ(motionError(""), "Motion01.dat: too few blocks: 0 data lines hold 0 complete bone blocks of 15 " + bones +
                                 "; first incomplete: bone rad");
  EXPECT_EQ(motionError(repeat(kBlock, 14)), "Motion01.dat: too few blocks: 56 data lines hold 14 complete bone "
                                             "blocks of 15 " + bones + "; first incomplete: bone mc5");
  EXPECT_EQ(motionError(repeat(kBlock, 3) + "1 0 0\n0 1\n0 0 1\n0 0 0\n" + repeat(kBlock, 11)),
            "Motion01.dat: line 14 (bone lun, row 2): expected 3 numbers, found 2");
  EXPECT_EQ(motionError(repeat(kBlock, 2) + "1 0 0 0\n0 1 0\n0 0 1\n0 0 0\n" + repeat(kBlock, 12)),
            "Motion01.dat: line 9 (bone sca, row 1): expected 3 numbers, found 4");
  EXPECT_EQ(motionError(repeat(kBlock, 2) + "1 0 0\n0 nan 0\n0 0 1\n0 0 0\n" + repeat(kBlock, 12)),
            "Motion01.dat: line 10 (bone sca, row 2): value 2 is 'nan' (expected a finite number)");
  EXPECT_EQ(motionError(repeat(kBlock, 2) + "1 0 0\n0 1 0\n0 0 1\n0 inf 0\n" + repeat(kBlock, 12)),
            "Motion01.dat: line 12 (bone sca, translation): value 2 is 'inf' (expected a finite number)");
  EXPECT_EQ(motionError(repeat(kBlock, 4) + "2 0 0\n0 2 0\n0 0 2\n0 0 0\n" + repeat(kBlock, 10)),
            "Motion01.dat: lines 17-20 (bone trq): rotation is not orthonormal: row 1 has squared length 4 "
            "(max |R R^T - I| = 3 > tolerance 9.9999999999999995e-07)");
  EXPECT_EQ(motionError(repeat(kBlock, 4) + "-1 0 0\n0 1 0\n0 0 1\n0 0 0\n" + repeat(kBlock, 10)),
            "Motion01.dat: lines 17-20 (bone trq): rotation has determinant -1 (expected 1 within "
            "9.9999999999999995e-07; the matrix is a reflection)");
  EXPECT_EQ(motionError(repeat(kBlock, 4) + "1 0 0\n0 1 x\n0 0 1\n0 0 0\n" + repeat(kBlock, 10)),
            "Motion01.dat: line 18 (bone trq, row 2): 'x' is not a number");
  EXPECT_EQ(motionError(repeat(kBlock, 15) + "1 2 3\n"),
            "Motion01.dat: line 61: unexpected data after the 15 bone blocks (60 lines); only blank lines may follow");
  EXPECT_EQ(motionError(repeat(kBlock, 2) + "\n" + repeat(kBlock, 13)),
            "Motion01.dat: line 9 (bone sca, row 1): blank line inside the 15 bone blocks (blank lines are allowed "
            "only at the end of the file)");
  EXPECT_EQ(motionError(repeat(kBlock, 15) + "\n \r\n"), "");
}

TEST(BadPoseInput, UnknownBonesAndPositionsInLookups) {
  const ck::PoseSeries s = ck::parsePosesJson(json(kIdentityRows), "poses.json");
  EXPECT_EQ(errorOf([&] { s.pose("xyz", "p1"); }), "unknown bone 'xyz'; known bones: lun");
  EXPECT_EQ(errorOf([&] { s.pose("lun", "p9"); }), "unknown position 'p9'; known positions: neutral (reference), p1");
  EXPECT_EQ(errorOf([&] { s.relativePose("lun", "rad", "p1"); }), "unknown bone 'rad'; known bones: lun");
  // The reference position gives the identity for a known bone.
  EXPECT_TRUE(s.pose("lun", "neutral").isApprox(ck::RigidTransform::identity()));
  EXPECT_EQ(errorOf([&] { ck::PoseReadOptions o; o.rigidTolerance = -1; ck::parsePosesJson("{}", "x.json", o); }),
            "pose reading: rigidTolerance is -1 (expected a finite number >= 0)");
}

TEST(BadPoseInput, NearlyRigidMatricesPassOnlyWithinTheTolerance) {
  // A rotation printed with 5 digits fails the default 1e-6 check; it passes with a relaxed
  // tolerance and is then projected to an exact rotation.
  const std::string six = json("[[0.70711, -0.70711, 0, 0], [0.70711, 0.70711, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]");
  EXPECT_THAT(errorOf([&] { ck::parsePosesJson(six, "six.json"); }), testing::HasSubstr("rotation is not orthonormal"));
  ck::PoseReadOptions o;
  o.rigidTolerance = 1e-4;
  o.projectToRotation = true;
  const ck::PoseSeries s = ck::parsePosesJson(six, "six.json", o);
  const Eigen::Matrix3d R = s.pose("lun", "p1").rotation;
  EXPECT_LT((R * R.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(BadPoseInput, FuzzerRegressionInputs) {
  const fs::path root = fs::path(CARPUS_SOURCE_DIR) / "fuzz" / "regressions";
  for (const char* kind : {"pose_json", "pose_csv", "motion"}) {
    if (!fs::is_directory(root / kind)) continue;
    for (const auto& e : fs::directory_iterator(root / kind)) {
      const std::string text = readText(e.path());
      const std::string kindName = kind;
      EXPECT_NE(errorOf([&] {
                  std::istringstream in(text);
                  if (kindName == "pose_json") ck::parsePosesJson(text, "r.json");
                  else if (kindName == "pose_csv") ck::parsePosesCsv(in, "r.csv");
                  else ck::parseMotionFile(in, "r.dat");
                }),
                "")
          << e.path();
    }
  }
}

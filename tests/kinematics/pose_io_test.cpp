#include "carpus/kinematics/pose_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <random>
#include <sstream>
#include <unistd.h>

#include "carpus/surface/error.h"

namespace ck = carpus::kinematics;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;

namespace {

ck::RigidTransform randomRigid(std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  return ck::RigidTransform{ck::rotationFromAngleAxis(Eigen::Vector3d(g(rng), g(rng), g(rng)), 1.5 * g(rng)),
                            Eigen::Vector3d(20 * g(rng), 20 * g(rng), 20 * g(rng))};
}

std::string messageOf(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const carpus::InvalidInput& e) {
    return e.what();
  }
  return "(no exception)";
}

std::string tempPath(const std::string& name) {
  const std::filesystem::path dir =
      std::filesystem::path(::testing::TempDir()) / ("carpus_kinematics_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}

void writeText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

// A Motion file body: 15 blocks (R rows, then T), `digits` significant digits, given separator/line end.
std::string motionText(const std::vector<ck::RigidTransform>& poses, const std::string& sep, const std::string& eol,
                       int digits = 17) {
  std::ostringstream os;
  os << std::setprecision(digits);
  for (const ck::RigidTransform& p : poses) {
    for (int i = 0; i < 3; ++i) os << p.rotation(i, 0) << sep << p.rotation(i, 1) << sep << p.rotation(i, 2) << eol;
    os << p.translation(0) << sep << p.translation(1) << sep << p.translation(2) << eol;
  }
  return os.str();
}

std::vector<ck::RigidTransform> randomPoses(std::mt19937& rng, int n = 15) {
  std::vector<ck::RigidTransform> poses;
  for (int i = 0; i < n; ++i) poses.push_back(randomRigid(rng));
  return poses;
}

// Replaces line `lineNo` (1-based) of LF-separated text.
std::string replaceLine(const std::string& text, int lineNo, const std::string& replacement) {
  std::istringstream in(text);
  std::ostringstream out;
  std::string line;
  for (int k = 1; std::getline(in, line); ++k) out << (k == lineNo ? replacement : line) << "\n";
  return out.str();
}

ck::PoseSeries sampleSeries(std::mt19937& rng) {
  ck::PoseSeries s("neutral");
  for (const char* pos : {"ext30", "flex30", "rad15"})
    for (const char* bone : {"rad", "sca", "lun", "cap"}) s.setPose(bone, pos, randomRigid(rng));
  return s;
}

void expectSameSeries(const ck::PoseSeries& a, const ck::PoseSeries& b, double tol) {
  EXPECT_EQ(a.referencePosition(), b.referencePosition());
  EXPECT_EQ(a.boneNames(), b.boneNames());
  EXPECT_EQ(a.positionNames(), b.positionNames());
  EXPECT_EQ(a.size(), b.size());
  for (const std::string& bone : a.boneNames())
    for (const std::string& pos : a.positionNames()) {
      ASSERT_EQ(a.hasStoredPose(bone, pos), b.hasStoredPose(bone, pos));
      if (a.hasStoredPose(bone, pos)) {
        EXPECT_TRUE(a.pose(bone, pos).isApprox(b.pose(bone, pos), tol, tol)) << bone << pos;
      }
    }
}

}  // namespace

TEST(PoseSeries, LookupsAndMessages) {
  std::mt19937 rng(41);
  ck::PoseSeries s = sampleSeries(rng);
  EXPECT_EQ(s.boneNames(), (std::vector<std::string>{"rad", "sca", "lun", "cap"}));
  EXPECT_EQ(s.positionNames(), (std::vector<std::string>{"ext30", "flex30", "rad15"}));
  EXPECT_EQ(s.size(), 12);
  EXPECT_TRUE(s.hasPose("lun", "neutral"));
  EXPECT_FALSE(s.hasStoredPose("lun", "neutral"));
  EXPECT_TRUE(s.pose("lun", "neutral").isApprox(ck::RigidTransform::identity(), 0.0, 0.0));
  EXPECT_THAT(messageOf([&] { s.pose("xyz", "ext30"); }),
              HasSubstr("unknown bone 'xyz'; known bones: rad, sca, lun, cap"));
  EXPECT_THAT(messageOf([&] { s.pose("lun", "p9"); }),
              HasSubstr("unknown position 'p9'; known positions: neutral (reference), ext30, flex30, rad15"));
  s.addPosition("uln20");
  EXPECT_THAT(messageOf([&] { s.pose("lun", "uln20"); }), HasSubstr("bone 'lun' has no pose in position 'uln20'"));
  EXPECT_THROW(s.setPose("", "ext30", ck::RigidTransform()), carpus::InvalidInput);

  // Relative pose / motion through the series.
  const ck::RigidTransform rel = s.relativePose("lun", "rad", "flex30");
  EXPECT_TRUE(rel.isApprox(s.pose("rad", "flex30").inverse() * s.pose("lun", "flex30"), 1e-15, 1e-13));
  EXPECT_TRUE(s.relativePose("lun", "rad", "neutral").isApprox(ck::RigidTransform::identity(), 0.0, 0.0));
  const ck::RigidTransform m = s.relativeMotion("lun", "rad", "ext30", "flex30");
  EXPECT_TRUE((m * s.relativePose("lun", "rad", "ext30")).isApprox(rel, 1e-12, 1e-10));
}

TEST(PoseJson, RoundTripIsExact) {
  std::mt19937 rng(42);
  ck::PoseSeries s = sampleSeries(rng);
  s.setPose("cap", "neutral", ck::RigidTransform::identity());  // an explicitly stored reference pose
  s.addBone("tpm");                                            // a bone without poses
  const std::string text = ck::posesToJson(s);
  EXPECT_THAT(text, AllOf(HasSubstr("\"reference\": \"neutral\""), HasSubstr("\"format\": \"carpus-poses\"")));
  expectSameSeries(s, ck::parsePosesJson(text, "mem.json"), 0.0);
  const std::string path = tempPath("poses.json");
  ck::writePosesJson(path, s);
  expectSameSeries(s, ck::readPosesJson(path), 0.0);
}

TEST(PoseJson, ReadsHandWrittenLayout) {
  const std::string text = R"({"reference": "neutral",
    "poses": {"lun": {"p1": [[0, -1, 0, 1.5], [1, 0, 0, -2], [0, 0, 1, 3], [0, 0, 0, 1]]},
              "sca": {"p1": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 7]]}}})";
  const ck::PoseSeries s = ck::parsePosesJson(text, "hand.json");
  EXPECT_EQ(s.boneNames(), (std::vector<std::string>{"lun", "sca"}));  // file order
  EXPECT_TRUE(s.pose("lun", "p1").apply(Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(1.5, -1, 3), 1e-15));
  EXPECT_EQ(s.pose("sca", "p1").translation, Eigen::Vector3d(0, 0, 7));
}

TEST(PoseJson, ErrorsNameFileBoneAndPosition) {
  EXPECT_THAT(messageOf([] { ck::parsePosesJson("{\"poses\": {", "bad.json"); }),
              AllOf(HasSubstr("bad.json: invalid JSON"), HasSubstr("parse error")));
  EXPECT_THAT(messageOf([] {
                ck::parsePosesJson(R"({"poses": {"lun": {"p1": [[1,0,0,0],[0,1.1,0,0],[0,0,1,0],[0,0,0,1]]}}})",
                                   "poses.json");
              }),
              AllOf(HasSubstr("poses.json: bone lun, position p1: rotation is not orthonormal"), HasSubstr("row 2")));
  EXPECT_THAT(messageOf([] {
                ck::parsePosesJson(R"({"poses": {"lun": {"p1": [[1,0,0,0],[0,1,0,null],[0,0,1,0],[0,0,0,1]]}}})",
                                   "poses.json");
              }),
              HasSubstr("poses.json: bone lun, position p1: row 2: expected 4 numbers, found null"));
  EXPECT_THAT(messageOf([] {
                ck::parsePosesJson(R"({"poses": {"lun": {"p1": [[1,0,0,0],[0,1,0,0]]}}})", "poses.json");
              }),
              HasSubstr("poses.json: bone lun, position p1: expected a 4x4 matrix"));
  EXPECT_THAT(messageOf([] {
                ck::parsePosesJson(R"({"bones": ["sca"], "poses": {"lun": {}}})", "poses.json");
              }),
              HasSubstr("bone 'lun' in \"poses\" is not listed in \"bones\" (sca)"));
  EXPECT_THAT(messageOf([] { ck::parsePosesJson(R"({"version": 2, "poses": {}})", "v.json"); }),
              HasSubstr("v.json: \"version\" is 2"));
  EXPECT_THAT(messageOf([] { ck::parsePosesJson(R"({"units": "m", "poses": {}})", "u.json"); }),
              HasSubstr("\"units\" is \"m\""));
  EXPECT_THAT(messageOf([] { ck::parsePosesJson(R"({"reference": "n"})", "m.json"); }),
              HasSubstr("m.json: missing \"poses\""));
  EXPECT_THAT(messageOf([] { ck::readPosesJson("/nonexistent/poses.json"); }),
              HasSubstr("/nonexistent/poses.json: cannot open"));
}

TEST(PoseCsv, RoundTripAndErrors) {
  std::mt19937 rng(43);
  const ck::PoseSeries s = sampleSeries(rng);
  std::ostringstream os;
  ck::writePosesCsv(os, s);
  EXPECT_THAT(os.str(), HasSubstr("# reference: neutral\nposition,bone,m00,m01,m02,m03,m10"));
  std::istringstream in(os.str());
  expectSameSeries(s, ck::parsePosesCsv(in, "mem.csv"), 0.0);
  const std::string path = tempPath("poses.csv");
  ck::writePosesCsv(path, s);
  expectSameSeries(s, ck::readPosesCsv(path), 0.0);

  const std::string header = "position,bone,m00,m01,m02,m03,m10,m11,m12,m13,m20,m21,m22,m23\r\n";
  auto parse = [](const std::string& text) {
    std::istringstream is(text);
    return ck::parsePosesCsv(is, "p.csv");
  };
  // CRLF, spaces around fields, blank lines.
  const ck::PoseSeries ok = parse("# reference: neutral\r\n" + header + "\r\n p1 , lun ,1,0,0,5,0,1,0,6,0,0,1,7\r\n");
  EXPECT_EQ(ok.pose("lun", "p1").translation, Eigen::Vector3d(5, 6, 7));
  EXPECT_EQ(ok.referencePosition(), "neutral");
  EXPECT_THAT(messageOf([&] { parse(header + "p1,lun,1,0,0,5,0,1,0,6,0,0,1\n"); }),
              HasSubstr("p.csv: line 2: expected 14 fields (position, bone, 12 numbers), found 13"));
  EXPECT_THAT(messageOf([&] { parse(header + "p1,lun,1,0,0,5,0,1,0,6,0,0,x,7\n"); }),
              HasSubstr("p.csv: line 2: field m22 is 'x', not a number"));
  EXPECT_THAT(messageOf([&] { parse(header + "p1,lun,1,0,0,5,0,1,0,6,0,0,nan,7\n"); }),
              HasSubstr("p.csv: line 2 (bone lun, position p1): row 3, column 3 is nan"));
  EXPECT_THAT(messageOf([&] { parse(header + "p1,lun,1,0,0,5,0,2,0,6,0,0,1,7\n"); }),
              AllOf(HasSubstr("p.csv: line 2 (bone lun, position p1): rotation is not orthonormal")));
  EXPECT_THAT(messageOf([&] { parse(header + "p1,lun,1,0,0,5,0,1,0,6,0,0,1,7\np1,lun,1,0,0,5,0,1,0,6,0,0,1,7\n"); }),
              HasSubstr("line 3: second pose of bone lun in position p1 (first on line 2)"));
  EXPECT_THAT(messageOf([&] { parse("p1,lun,1,0,0,5,0,1,0,6,0,0,1,7\n"); }), HasSubstr("p.csv: line 1: expected the header"));
  EXPECT_THAT(messageOf([&] { parse(""); }), HasSubstr("no header line"));

  ck::PoseSeries bad("neutral");
  bad.setPose("a,b", "p1", ck::RigidTransform());
  std::ostringstream sink;
  EXPECT_THAT(messageOf([&] { ck::writePosesCsv(sink, bad); }), HasSubstr("bone name 'a,b' cannot be written"));
}

TEST(MotionFile, ReadsCrlfTabsAndTrailingBlankLines) {
  std::mt19937 rng(44);
  const std::vector<ck::RigidTransform> poses = randomPoses(rng);
  for (const auto& [sep, eol] : std::vector<std::pair<std::string, std::string>>{
           {" ", "\n"}, {"\t", "\r\n"}, {"  \t ", "\n"}, {"\t", "\n"}}) {
    std::istringstream in(motionText(poses, sep, eol) + eol + "   " + eol + eol);
    const std::vector<ck::RigidTransform> read = ck::parseMotionFile(in, "Motion01.dat");
    ASSERT_EQ(read.size(), 15u);
    for (size_t b = 0; b < 15; ++b) EXPECT_TRUE(read[b].isApprox(poses[b], 0.0, 0.0)) << b;
  }
  // Leading spaces, signs and exponents.
  std::string text = motionText(poses, " ", "\n");
  text = replaceLine(text, 4, "  +1.5e1\t-2.0E-1 3");
  std::istringstream in(text);
  EXPECT_EQ(ck::parseMotionFile(in, "m")[0].translation, Eigen::Vector3d(15.0, -0.2, 3.0));
  // A UTF-8 byte order mark is skipped.
  std::istringstream bom("\xEF\xBB\xBF" + motionText(poses, " ", "\r\n"));
  EXPECT_TRUE(ck::parseMotionFile(bom, "m")[0].isApprox(poses[0], 0.0, 0.0));
  EXPECT_EQ(ck::motionFileBones()[3], "lun");
  EXPECT_EQ(ck::motionFileBones()[14], "mc5");
}

TEST(MotionFile, MalformedFilesGiveLocatedMessages) {
  std::mt19937 rng(45);
  const std::string good = motionText(randomPoses(rng), " ", "\n");
  auto parse = [](const std::string& text) {
    std::istringstream in(text);
    return ck::parseMotionFile(in, "Motion03.dat");
  };
  EXPECT_THAT(messageOf([&] { parse(replaceLine(good, 14, "0.1 0.2")); }),
              HasSubstr("Motion03.dat: line 14 (bone lun, row 2): expected 3 numbers, found 2"));
  EXPECT_THAT(messageOf([&] { parse(replaceLine(good, 16, "1 2 3 4")); }),
              HasSubstr("Motion03.dat: line 16 (bone lun, translation): expected 3 numbers, found 4"));
  EXPECT_THAT(messageOf([&] { parse(replaceLine(good, 22, "0.1 abc 0.3")); }),
              HasSubstr("Motion03.dat: line 22 (bone pis, row 2): 'abc' is not a number"));
  EXPECT_THAT(messageOf([&] { parse(replaceLine(good, 5, "nan 0 0")); }),
              HasSubstr("Motion03.dat: line 5 (bone uln, row 1): value 1 is 'nan' (expected a finite number)"));
  EXPECT_THAT(messageOf([&] { parse(replaceLine(good, 14, "0.5 0.5 0.5")); }),
              AllOf(HasSubstr("Motion03.dat: lines 13-16 (bone lun): rotation is not orthonormal")));
  EXPECT_THAT(messageOf([&] { parse(replaceLine(good, 9, "")); }),
              HasSubstr("Motion03.dat: line 9 (bone sca, row 1): blank line inside the 15 bone blocks"));
  // Too few blocks: the file stops inside the block of pis.
  std::string shortText;
  {
    std::istringstream in(good);
    std::string line;
    for (int k = 0; k < 22 && std::getline(in, line); ++k) shortText += line + "\r\n";
  }
  EXPECT_THAT(messageOf([&] { parse(shortText + "\r\n\r\n"); }),
              AllOf(HasSubstr("Motion03.dat: too few blocks: 22 data lines hold 5 complete bone blocks of 15"),
                    HasSubstr("first incomplete: bone pis")));
  EXPECT_THAT(messageOf([&] { parse(""); }), HasSubstr("too few blocks: 0 data lines"));
  EXPECT_THAT(messageOf([&] { parse(good + "1 2 3\n"); }),
              HasSubstr("Motion03.dat: line 61: unexpected data after the 15 bone blocks"));
  EXPECT_THAT(messageOf([&] { parse(good + "\n\n1 2 3\n"); }), HasSubstr("line 63: unexpected data"));
  EXPECT_THAT(messageOf([] { ck::readMotionFile("/nonexistent/Motion01.dat"); }),
              HasSubstr("/nonexistent/Motion01.dat: cannot open"));
}

TEST(MotionFile, SixDigitFilesAndProjection) {
  std::mt19937 rng(46);
  const std::vector<ck::RigidTransform> poses = randomPoses(rng);
  // 6 significant digits, as printed by many tools: |R R^T - I| reaches ~1e-6, above the default
  // tolerance, so such files are read with a looser tolerance and projected.
  const std::string text = motionText(poses, "\t", "\n", 6);
  ck::PoseReadOptions loose;
  loose.rigidTolerance = 1e-5;
  std::istringstream in(text);
  const std::vector<ck::RigidTransform> raw = ck::parseMotionFile(in, "m", loose);
  ck::PoseReadOptions opt = loose;
  opt.projectToRotation = true;
  std::istringstream in2(text);
  const std::vector<ck::RigidTransform> projected = ck::parseMotionFile(in2, "m", opt);
  for (size_t b = 0; b < 15; ++b) {
    const Eigen::Matrix3d& r = projected[b].rotation;
    EXPECT_LT((r * r.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-14);
    EXPECT_LT((r - poses[b].rotation).cwiseAbs().maxCoeff(), 1e-5);
    EXPECT_LT((raw[b].rotation - poses[b].rotation).cwiseAbs().maxCoeff(), 1e-5);
  }
  // A stricter tolerance rejects the 6-digit rotations.
  ck::PoseReadOptions strict;
  strict.rigidTolerance = 1e-9;
  std::istringstream in3(text);
  EXPECT_THAT(messageOf([&] { ck::parseMotionFile(in3, "m", strict); }), HasSubstr("m: lines 1-4 (bone rad)"));
}

TEST(MotionFile, WriteReadRoundTripAndSeries) {
  std::mt19937 rng(47);
  const std::vector<ck::RigidTransform> poses = randomPoses(rng);
  const std::string in1 = tempPath("Motion01.dat");
  writeText(in1, motionText(poses, "\t", "\r\n"));
  ck::PoseSeries series("neutral");
  ck::addMotionFile(series, in1, "flex30");
  EXPECT_EQ(series.boneNames().size(), 15u);
  EXPECT_EQ(series.boneNames()[2], "sca");
  EXPECT_TRUE(series.pose("mc3", "flex30").isApprox(poses[12], 0.0, 0.0));

  const std::string out = tempPath("Motion01_out.dat");
  ck::writeMotionFile(out, series, "flex30");
  const std::vector<ck::RigidTransform> back = ck::readMotionFile(out);
  for (size_t b = 0; b < 15; ++b) EXPECT_TRUE(back[b].isApprox(poses[b], 0.0, 0.0)) << b;
  // The reference position writes identities.
  std::ostringstream ref;
  ck::writeMotionFile(ref, series, "neutral");
  EXPECT_THAT(ref.str(), HasSubstr("1\t0\t0\n0\t1\t0\n0\t0\t1\n0\t0\t0\n"));

  ck::PoseSeries partial("neutral");
  partial.setPose("rad", "p1", ck::RigidTransform());
  const std::string missing = tempPath("Motion_missing.dat");
  EXPECT_THAT(messageOf([&] { ck::writeMotionFile(missing, partial, "p1"); }), HasSubstr("unknown bone 'uln'"));
  EXPECT_FALSE(std::filesystem::exists(missing));
  EXPECT_THAT(messageOf([&] { ck::writeMotionFile(missing, series, "ext30"); }), HasSubstr("unknown position 'ext30'"));
}

// The CLI rows of the bad-input matrix (docs/reliability.md): every wrong command line exits with
// 2 and bad input with 1, with one line "carpus: error: <message>" on stderr, nothing on stdout and
// no output file (nor a temporary one) left behind. Runs the built tool (CARPUS_CLI) in a
// temporary folder, as tests/apps/cli_test.cpp does.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "cli_run.h"

namespace fs = std::filesystem;
using carpus::test::CliRun;
using carpus::test::readText;

namespace {

const std::string kGenerators = std::string(CARPUS_SOURCE_DIR) + "/data/generators/";

class BadCliInput : public carpus::test::CliFolderTest {
 protected:
  void SetUp() override {
    CliFolderTest::SetUp();
    write("cube.obj", readText(kGenerators + "cube.obj"));
    write("nan.obj", "v 0 0 0\nv 1 nan 0\n");
    write("empty.obj", "");
    write("nan.xyz", "1 2 3\n4 nan 6\n");
    write("empty.xyz", "");
    write("one.xyz", "1 2 3\n");
    write("huge.xyz", "0 0 0\n1 0 0\n0 1 0\n0 0 1\n1 1 0\n1 0 1\n0 1 1\n1 1 1\n0 0 1e155\n");
    write("scaled.json", R"({"reference": "neutral", "poses": {"lun": {"p1": [[2,0,0,0],[0,2,0,0],[0,0,2,0],[0,0,0,1]]}}})");
    write("overflow.json", R"({"reference": "neutral", "poses": {"lun": {"p1": [[1,0,0,1e400],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}})");
    write("ok.json", R"({"reference": "neutral", "poses": {"rad": {"p1": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}, "lun": {"p1": [[1,0,0,1],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}})");
    ASSERT_EQ(carpus("surface cube.obj -o cube.surface").code, 0);
    inputs_ = files();
  }
  void write(const std::string& name, const std::string& content) const {
    std::ofstream(dir_ / name, std::ios::binary) << content;
  }

  /// Everything in the folder, folders too, sorted (so a left-over folder counts as well).
  std::vector<std::string> files() const {
    std::vector<std::string> names;
    for (const auto& e : fs::recursive_directory_iterator(dir_))
      names.push_back(fs::relative(e.path(), dir_).string());
    std::sort(names.begin(), names.end());
    return names;
  }

  /// `carpus args` fails with `code` and exactly the error line "carpus: error: <message>", prints
  /// nothing on stdout and leaves the folder as it was (no output, no temporary file).
  void expectFailure(const std::string& args, int code, const std::string& message) const {
    SCOPED_TRACE("carpus " + args);
    const CliRun r = carpus(args);
    EXPECT_EQ(r.code, code) << r.err;
    EXPECT_EQ(r.err, "carpus: error: " + message + "\n");
    EXPECT_TRUE(r.out.empty()) << r.out;
    EXPECT_EQ(files(), inputs_);
  }

  std::vector<std::string> inputs_;
};

}  // namespace

TEST_F(BadCliInput, NumbersOutOfRangeAreUsageErrors) {
  const std::string k = "--k: continuity k must be an integer >= 1 or 'inf', got ";
  expectFailure("surface cube.obj -o o.surface --k 0", 2, k + "'0'");
  expectFailure("surface cube.obj -o o.surface --k -3", 2, k + "'-3'");
  expectFailure("surface cube.obj -o o.surface --k 99999999999", 2, k + "'99999999999'");
  expectFailure("surface cube.obj -o o.surface --k nan", 2, k + "'nan'");
  expectFailure("surface cube.obj -o o.surface --levels 99", 2, "--levels: Value 99 not in range 1 to 6");
  expectFailure("surface cube.obj -o o.surface --levels 1e3", 2, "--levels: Value 1e3 not in range 1 to 6");
  expectFailure("tessellate cube.surface -o t.ply --resolution 0", 2, "--resolution: Value 0 not in range 1 to 256");
  expectFailure("tessellate cube.surface -o t.ply --resolution 1e10", 2,
                "--resolution: Value 1e10 not in range 1 to 256");
  expectFailure("distance cube.surface one.xyz -o d.csv --threads -1", 2, "--threads: Value -1 not in range 0 to 1024");
  expectFailure("inspect cube.surface --samples 0", 2, "--samples: Value 0 not in range 1 to 100000000");
  expectFailure("kinematics ok.json -o t.csv --min-angle 100", 2,
                "--min-angle: Value 100 not in range 0.000000 to 90.000000");
}

TEST_F(BadCliInput, ValuesTheLibraryRejectsAreInputErrors) {
  // Accepted by the command line (CLI11's Range lets NaN through; the scale has no range check) and
  // rejected by the library's validation: exit 1, still without any output.
  expectFailure("phantom --shape lunate --noise-mm nan -o ph", 1,
                "CtOptions.noiseSigma is nan mm; expected a finite value >= 0");
  expectFailure("phantom --shape nonexistent -o ph", 1,
                "unknown phantom shape 'nonexistent'; known shapes: scaphoid, lunate, capitate, torus, radius, triquetrum, pisiform, trapezium, trapezoid, hamate, ulna, metacarpal");
  expectFailure("convert cube.obj o.ply --scale 0", 1,
                "cube.obj: MeshReadOptions::unitScale must be positive and finite, got 0");
  expectFailure("convert cube.obj o.ply --scale nan", 1,
                "cube.obj: MeshReadOptions::unitScale must be positive and finite, got nan");
  expectFailure("convert cube.obj o.ply --scale -1", 1,
                "cube.obj: MeshReadOptions::unitScale must be positive and finite, got -1");
}

TEST_F(BadCliInput, BadInputFilesExitWith1AndWriteNothing) {
  expectFailure("surface nan.obj -o o.surface", 1, "nan.obj: line 2: vertex 1 has a non-finite coordinate");
  expectFailure("surface empty.obj -o o.surface", 1, "empty.obj: has no vertices");
  expectFailure("fit empty.xyz -g cube.obj -o f.surface", 1, "empty.xyz: fit: 0 data points; a fit needs at least 20");
  expectFailure("fit one.xyz -g cube.obj -o f.surface", 1, "one.xyz: fit: 1 data points; a fit needs at least 20");
  expectFailure("fit nan.xyz -g cube.obj -o f.surface", 1, "nan.xyz: line 2: point 1 has a non-finite coordinate");
  expectFailure("distance cube.surface nan.xyz -o d.csv", 1, "nan.xyz: line 2: point 1 has a non-finite coordinate");
  expectFailure("register cube.surface nan.xyz -o r.json", 1, "nan.xyz: line 2: point 1 has a non-finite coordinate");
  expectFailure("register cube.surface huge.xyz -o r.json", 1,
                "huge.xyz: registration: point row 8 (0-based) is (0, 0, 1e+155): a coordinate beyond 1e150 mm, where "
                "squared distances overflow");
  expectFailure("distance cube.surface huge.xyz -o d.csv", 1,
                "huge.xyz: point 8 (0, 0, 1e+155) has a coordinate beyond 1e150 mm, where squared distances overflow");
  expectFailure("convert nan.obj o.ply", 1, "nan.obj: line 2: vertex 1 has a non-finite coordinate");
  expectFailure("tessellate nan.obj -o t.ply", 1,
                "nan.obj: line 1: not a carpus surface file (expected the header 'carpus-surface 1')");
  expectFailure("inspect empty.obj", 1,
                "empty.obj: file ends after line 0 (truncated); expected the header 'carpus-surface 1'");
  expectFailure("kinematics scaled.json -o t.csv", 1,
                "scaled.json: bone lun, position p1: rotation is not orthonormal: row 1 has squared length 4 "
                "(max |R R^T - I| = 3 > tolerance 9.9999999999999995e-07)");
  expectFailure("kinematics overflow.json -o t.csv", 1,
                "overflow.json: invalid JSON: [json.exception.out_of_range.406] number overflow parsing '1e400'");
  expectFailure("kinematics ok.json -o t.csv --reference xyz", 1, "unknown reference bone 'xyz'; known bones: rad, lun");
}

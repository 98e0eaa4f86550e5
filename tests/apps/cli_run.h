// Running the built `carpus` executable (CARPUS_CLI) from a test: a fixture with its own temporary
// folder, the exit code and both output streams of a run, and the checks every CLI test shares.
#pragma once

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

namespace carpus::test {

inline std::string readText(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// `s` single-quoted for the shell.
inline std::string shellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

struct CliRun {
  int code = -1;  ///< exit status; -1 when the process did not exit normally
  std::string out, err;
};

/// A test with a fresh temporary folder (removed afterwards) in which `carpus` runs.
class CliFolderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string pattern = (std::filesystem::temp_directory_path() / "carpus-cli-test-XXXXXX").string();
    ASSERT_NE(::mkdtemp(pattern.data()), nullptr);
    dir_ = pattern;
  }
  void TearDown() override {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  /// Runs `[env] carpus <args>` in the temporary folder; `env` e.g. "CARPUS_X=1 ".
  CliRun carpus(const std::string& args, const std::string& env = "") const {
    const std::string out = (dir_ / ".stdout").string(), err = (dir_ / ".stderr").string();
    const std::string command = "cd " + shellQuote(dir_.string()) + " && " + env + shellQuote(CARPUS_CLI) + " " +
                                args + " > " + shellQuote(out) + " 2> " + shellQuote(err);
    const int status = std::system(command.c_str());
    CliRun r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = readText(out);
    r.err = readText(err);
    std::filesystem::remove(out);
    std::filesystem::remove(err);
    return r;
  }

  /// Files under the temporary folder (recursively, relative paths).
  std::vector<std::string> files() const {
    std::vector<std::string> names;
    for (const auto& e : std::filesystem::recursive_directory_iterator(dir_))
      if (e.is_regular_file()) names.push_back(std::filesystem::relative(e.path(), dir_).string());
    return names;
  }

  std::filesystem::path dir_;
};

}  // namespace carpus::test

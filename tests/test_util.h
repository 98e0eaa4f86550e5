// Helpers the GoogleTest suites share: the message of an expected InvalidInput, a file's bytes, and
// a fresh temporary folder per test.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <exception>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "carpus/surface/error.h"

namespace carpus::test {

/// The message of the carpus::InvalidInput thrown by `f`, or "" when it returns. Any other exception
/// is a test failure (and its message is returned prefixed "(other exception) ").
template <typename F>
std::string errorOf(F&& f) {
  try {
    f();
  } catch (const carpus::InvalidInput& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not an InvalidInput: " << e.what();
    return std::string("(other exception) ") + e.what();
  }
  return "";
}

/// errorOf, and a test failure when `f` throws nothing.
template <typename F>
std::string requiredErrorOf(F&& f) {
  std::string message = carpus::test::errorOf(std::forward<F>(f));
  if (message.empty()) ADD_FAILURE() << "expected InvalidInput, nothing was thrown";
  return message;
}

/// The bytes of a file ("" when it cannot be read).
inline std::string readText(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// A fresh folder under the system temp dir ("<prefix>_<pid>_<n>"), removed with its content (also
/// read-only content) when the object goes.
class TempDir {
 public:
  explicit TempDir(const std::string& prefix = "carpus_test") {
    static std::atomic<int> counter{0};
    path_ = std::filesystem::temp_directory_path() /
            (prefix + "_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::permissions(path_, std::filesystem::perms::owner_all, std::filesystem::perm_options::add, ec);
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  /// Path of `name` in the folder.
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  /// Writes `content` (binary) to `name`; returns its path.
  std::string write(const std::string& name, const std::string& content) const {
    const std::string p = file(name);
    std::ofstream(p, std::ios::binary) << content;
    return p;
  }
  /// Names of the folder's entries, sorted.
  std::vector<std::string> entries() const {
    std::vector<std::string> r;
    for (const auto& e : std::filesystem::directory_iterator(path_)) r.push_back(e.path().filename().string());
    std::sort(r.begin(), r.end());
    return r;
  }
  std::size_t count() const { return entries().size(); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

}  // namespace carpus::test

// Helpers shared by the carpus subcommands (commands.h).
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>

#include "carpus/surface/atomic_file.h"
#include "carpus/surface/chart_atlas.h"
#include "carpus/surface/error.h"
#include "commands.h"

namespace carpus::cli {

std::vector<Command>& commandRegistry() {
  static std::vector<Command> registry;
  return registry;
}

namespace {

// Integer >= 1, or "inf"/"infinity"; false when `text` is neither.
bool tryParseContinuity(const std::string& text, int& k) {
  if (text == "inf" || text == "infinity" || text == "Inf" || text == "INF") {
    k = kSmoothInfinity;
    return true;
  }
  if (text.empty() || text.size() > 9) return false;
  for (char c : text)
    if (c < '0' || c > '9') return false;
  const int value = std::stoi(text);
  if (value < 1) return false;
  k = value;
  return true;
}

}  // namespace

const CLI::Validator& continuityValidator() {
  static const CLI::Validator validator(
      [](std::string& text) -> std::string {
        int k = 0;
        if (tryParseContinuity(text, k)) return {};
        return "continuity k must be an integer >= 1 or 'inf', got '" + text + "'";
      },
      "", "Continuity");
  return validator;
}

int parseContinuity(const std::string& text) {
  int k = 0;
  if (!tryParseContinuity(text, k))
    throw UsageError("continuity k must be an integer >= 1 or 'inf', got '" + text + "'");
  return k;
}

nlohmann::json continuityJson(int k) {
  if (k == kSmoothInfinity) return "inf";
  return k;
}

void checkOutputFolder(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::path p = fs::absolute(fs::path(path), ec);
  if (fs::exists(p, ec)) {
    if (!fs::is_directory(p, ec)) throw InvalidInput(path + ": cannot write there: not a folder");
    return;
  }
  while (!p.empty() && !fs::exists(p, ec) && p != p.parent_path()) p = p.parent_path();
  if (!fs::is_directory(p, ec))
    throw InvalidInput(path + ": cannot create the folder: " + p.string() + " is not a folder");
}

void beginOutputWrites(const std::string& dir, const std::string& marker) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path markerPath = fs::path(dir) / marker;
  fs::remove(markerPath, ec);
  if (ec) throw InvalidInput(markerPath.string() + ": cannot remove the previous run's marker: " + ec.message());
  removeStaleTemporaryFiles(dir);
}

void checkOutputPath(const std::string& path) {
  namespace fs = std::filesystem;
  if (path.empty()) CARPUS_THROW_INPUT("output path is empty");
  const fs::path target(path);
  std::error_code ec;
  if (fs::is_directory(target, ec)) CARPUS_THROW_INPUT(path, ": cannot write: it is a folder");
  fs::path folder = target.parent_path();
  if (folder.empty()) folder = ".";
  if (!fs::exists(folder, ec))
    CARPUS_THROW_INPUT(path, ": cannot write: folder '", folder.string(), "' does not exist");
  if (!fs::is_directory(folder, ec))
    CARPUS_THROW_INPUT(path, ": cannot write: '", folder.string(), "' is not a folder");
  if (::access(folder.c_str(), W_OK | X_OK) != 0)
    CARPUS_THROW_INPUT(path, ": cannot write: folder '", folder.string(), "' is not writable");
}

std::string findDataFile(const std::string& relativePath) {
  namespace fs = std::filesystem;
  std::vector<std::string> folders;
  if (const char* env = std::getenv("CARPUS_DATA_DIR"); env && *env) folders.emplace_back(env);
#ifdef CARPUS_DATA_DIR
  folders.emplace_back(CARPUS_DATA_DIR);
#endif
#ifdef CARPUS_INSTALLED_DATA_DIR
  folders.emplace_back(CARPUS_INSTALLED_DATA_DIR);
#endif
  std::string searched;
  for (const std::string& folder : folders) {
    const fs::path candidate = fs::path(folder) / relativePath;
    std::error_code ec;
    if (fs::is_regular_file(candidate, ec)) return candidate.string();
    searched += (searched.empty() ? "" : ", ") + folder;
  }
  CARPUS_THROW_INPUT("cannot find the bundled data file ", relativePath, " (searched: ",
                     searched.empty() ? std::string("no folders") : searched,
                     "; set CARPUS_DATA_DIR to the carpus data folder)");
}

void printJson(const nlohmann::json& value) { std::cout << value.dump() << std::endl; }

}  // namespace carpus::cli

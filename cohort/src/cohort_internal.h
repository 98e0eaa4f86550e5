// Helpers shared by the cohort sources (not installed): file reading, content hashes, the output
// folder layout, number formatting for the cohort tables.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace carpus::cohort::detail {

namespace fs = std::filesystem;

/// The whole file; throws InvalidInput "<path>: cannot open <what>" / "cannot read".
std::string readText(const std::string& path, const std::string& what);

/// 64-bit FNV-1a of the bytes, as 16 lower-case hex digits (change detection, not security).
std::string hashHex(const std::string& bytes);

/// [A-Za-z0-9._-]+, not "." or "..": safe as a file or folder name.
bool isSafeName(const std::string& name);

/// Output layout (docs/cohort.md): DIR/subjects/<id>, <id>.partial, <id>.failed.json.
inline fs::path subjectsFolder(const std::string& dir) { return fs::path(dir) / "subjects"; }
inline fs::path subjectFolder(const std::string& dir, const std::string& id) { return subjectsFolder(dir) / id; }
inline fs::path partialFolder(const std::string& dir, const std::string& id) {
  return subjectsFolder(dir) / (id + ".partial");
}
inline fs::path failedFile(const std::string& dir, const std::string& id) {
  return subjectsFolder(dir) / (id + ".failed.json");
}

/// Shortest text that reads back to the same double ("" for non-finite values).
std::string number(double x);
/// A threshold as it appears in column names (10 significant digits, as analysis' results.csv).
std::string thresholdLabel(double t);

}  // namespace carpus::cohort::detail

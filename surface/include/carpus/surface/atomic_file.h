// Atomic file writing: the content goes to a temporary file next to the target, which replaces the
// target by rename() only when everything was written. A failed or abandoned write leaves the target
// as it was (absent or with its old content) and removes the temporary file.
#pragma once

#include <fstream>
#include <functional>
#include <ostream>
#include <string>

namespace carpus {

/// A file written atomically: `AtomicFile f(path); f.stream() << ...; f.commit();`.
/// The data is written to "<path>.tmp.<pid>.<n>" in the target's folder (so rename() stays on one
/// file system); commit() flushes, closes and renames it onto `path`. Destroying the object without
/// a successful commit() removes the temporary file. Errors throw InvalidInput naming `path`.
class AtomicFile {
 public:
  /// Creates the temporary file; throws InvalidInput "<path>: cannot create ..." when impossible
  /// (missing or read-only folder, ...).
  explicit AtomicFile(std::string path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  /// Binary output stream of the temporary file.
  std::ostream& stream() { return out_; }
  /// Flushes, closes and renames the temporary file onto the target; throws InvalidInput on any
  /// write, close or rename error (the temporary file is then removed).
  void commit();

  const std::string& path() const { return path_; }
  const std::string& temporaryPath() const { return temp_; }
  bool committed() const { return committed_; }

 private:
  std::string path_;
  std::string temp_;
  std::ofstream out_;
  bool committed_ = false;
};

/// Calls `write` with the stream of an AtomicFile for `path` and commits it. If `write` throws, the
/// exception propagates and the target is left untouched.
void writeFileAtomically(const std::string& path, const std::function<void(std::ostream&)>& write);

/// Removes the temporary files "<name>.tmp.<pid>.<n>" under `folder` (recursively) whose writing
/// process no longer runs: what a killed run leaves behind. Files of running processes (another
/// carpus writing there right now) are kept. Returns the number removed; a missing folder is 0.
int removeStaleTemporaryFiles(const std::string& folder);

/// Fault injection for tests of interrupted runs: when the environment variable
/// CARPUS_FAULT_EXIT_AT_WRITE is N > 0, the N-th AtomicFile of the process (counting from 1) ends
/// the process with _Exit(86) right after creating its temporary file, as a kill during a write
/// would. Read once per process; unset (the normal case) costs nothing.
inline constexpr int kFaultExitStatus = 86;

}  // namespace carpus

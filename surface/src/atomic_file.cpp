#include "carpus/surface/atomic_file.h"

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <vector>

#include "carpus/surface/error.h"

namespace carpus {

namespace {
std::atomic<unsigned> temporaryCounter{0};

std::string errnoText(int err) { return err != 0 ? std::strerror(err) : "unknown error"; }

/// CARPUS_FAULT_EXIT_AT_WRITE as a number (0 when unset or not a positive number).
unsigned faultExitAtWrite() {
  static const unsigned n = [] {
    const char* v = std::getenv("CARPUS_FAULT_EXIT_AT_WRITE");
    if (v == nullptr || *v == '\0') return 0u;
    char* end = nullptr;
    const unsigned long x = std::strtoul(v, &end, 10);
    return (end != nullptr && *end == '\0' && x > 0 && x < 1000000000ul) ? static_cast<unsigned>(x) : 0u;
  }();
  return n;
}
}  // namespace

AtomicFile::AtomicFile(std::string path) : path_(std::move(path)) {
  if (path_.empty()) CARPUS_THROW_INPUT("cannot write a file with an empty path");
  temp_ = path_ + ".tmp." + std::to_string(static_cast<long>(::getpid())) + "." +
          std::to_string(temporaryCounter.fetch_add(1));
  errno = 0;
  out_.open(temp_, std::ios::binary | std::ios::out | std::ios::trunc);
  if (!out_.is_open()) {
    const int err = errno;
    CARPUS_THROW_INPUT(path_, ": cannot create file for writing (temporary file ", temp_,
                       "): ", errnoText(err));
  }
  if (const unsigned fault = faultExitAtWrite(); fault != 0 && temporaryCounter.load() == fault) {
    out_ << "partial";
    out_.flush();
    std::_Exit(kFaultExitStatus);
  }
}

AtomicFile::~AtomicFile() {
  if (committed_) return;
  if (out_.is_open()) out_.close();
  std::remove(temp_.c_str());
}

void AtomicFile::commit() {
  if (committed_) return;
  errno = 0;
  out_.flush();
  const bool writeOk = static_cast<bool>(out_);
  int err = errno;
  out_.close();
  if (!writeOk || out_.fail()) {
    if (err == 0) err = errno;
    std::remove(temp_.c_str());
    CARPUS_THROW_INPUT(path_, ": writing failed: ", errnoText(err));
  }
  if (std::rename(temp_.c_str(), path_.c_str()) != 0) {
    err = errno;
    std::remove(temp_.c_str());
    CARPUS_THROW_INPUT(path_, ": cannot replace the file (rename from ", temp_, "): ", errnoText(err));
  }
  committed_ = true;
}

void writeFileAtomically(const std::string& path, const std::function<void(std::ostream&)>& write) {
  AtomicFile file(path);
  write(file.stream());
  file.commit();
}

namespace {
/// The pid of a temporary file name "<name>.tmp.<pid>.<n>" (<name> not empty), or -1.
long temporaryFilePid(const std::string& name) {
  auto digitsBefore = [&](std::size_t end) {  // start of the digit run ending at `end` (exclusive)
    std::size_t b = end;
    while (b > 0 && name[b - 1] >= '0' && name[b - 1] <= '9') --b;
    return b;
  };
  const std::size_t nStart = digitsBefore(name.size());
  if (nStart == name.size() || nStart == 0 || name[nStart - 1] != '.') return -1;
  const std::size_t pidEnd = nStart - 1, pidStart = digitsBefore(pidEnd);
  if (pidStart == pidEnd || pidEnd - pidStart > 9) return -1;
  static const std::string tag = ".tmp.";
  if (pidStart < tag.size() + 1 || name.compare(pidStart - tag.size(), tag.size(), tag) != 0) return -1;
  return std::strtol(name.substr(pidStart, pidEnd - pidStart).c_str(), nullptr, 10);
}
}  // namespace

int removeStaleTemporaryFiles(const std::string& folder) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) return 0;
  std::vector<fs::path> stale;
  for (fs::recursive_directory_iterator it(folder, fs::directory_options::skip_permission_denied, ec), end;
       !ec && it != end; it.increment(ec)) {
    if (!it->is_regular_file(ec)) continue;
    const long pid = temporaryFilePid(it->path().filename().string());
    // kill(pid, 0) fails with ESRCH when no such process exists (EPERM: it exists, not ours).
    if (pid > 0 && pid != static_cast<long>(::getpid()) && ::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH)
      stale.push_back(it->path());
  }
  int removed = 0;
  for (const fs::path& p : stale)
    if (fs::remove(p, ec)) ++removed;
  return removed;
}

}  // namespace carpus

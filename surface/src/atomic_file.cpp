#include "carpus/surface/atomic_file.h"

#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>

#include "carpus/surface/error.h"

namespace carpus {

namespace {
std::atomic<unsigned> temporaryCounter{0};

std::string errnoText(int err) { return err != 0 ? std::strerror(err) : "unknown error"; }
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

}  // namespace carpus

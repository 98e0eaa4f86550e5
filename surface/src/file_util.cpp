#include "file_util.h"

#include <sys/stat.h>

#include <cctype>
#include <charconv>
#include <cstdlib>
#include <system_error>
#include <cerrno>
#include <cstring>
#include <fstream>

#include "carpus/surface/error.h"

namespace carpus::detail {

std::string lowerExtension(const std::string& path) {
  const std::size_t slash = path.find_last_of("/\\");
  const std::size_t dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string ext = path.substr(dot);
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext;
}

std::string readWholeFile(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    const int err = errno;
    CARPUS_THROW_INPUT(path, ": cannot open file: ", std::strerror(err));
  }
  if (S_ISDIR(st.st_mode)) CARPUS_THROW_INPUT(path, ": is a directory, not a file");
  if (!S_ISREG(st.st_mode) && !S_ISFIFO(st.st_mode)) CARPUS_THROW_INPUT(path, ": is not a regular file");
  errno = 0;
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    CARPUS_THROW_INPUT(path, ": cannot open file: ", err ? std::strerror(err) : "unknown error");
  }
  std::string content;
  if (S_ISREG(st.st_mode) && st.st_size > 0) content.reserve(static_cast<std::size_t>(st.st_size));
  char buffer[1 << 16];
  while (in) {
    in.read(buffer, sizeof buffer);
    content.append(buffer, static_cast<std::size_t>(in.gcount()));
  }
  if (in.bad()) CARPUS_THROW_INPUT(path, ": read error after ", content.size(), " bytes");
  return content;
}

bool parseDouble(std::string_view s, double& v) {
  if (s.empty()) return false;
  const char* b = s.data();
  const char* e = b + s.size();
  if (*b == '+') {
    ++b;
    if (b == e || *b == '-' || *b == '+') return false;
  }
  const auto r = std::from_chars(b, e, v, std::chars_format::general);
  if (r.ptr != e) return false;
  if (r.ec == std::errc::result_out_of_range) {  // overflow -> inf, underflow -> 0 (as strtod)
    const std::string copy(b, e);
    v = std::strtod(copy.c_str(), nullptr);
    return true;
  }
  return r.ec == std::errc();
}

}  // namespace carpus::detail

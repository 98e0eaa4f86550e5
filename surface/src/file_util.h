// Small file helpers shared by the readers and writers (internal).
#pragma once

#include <string>

namespace carpus::detail {

/// Extension of `path` including the dot, lower-case; "" when there is none (a dot in a folder name
/// does not count).
std::string lowerExtension(const std::string& path);

/// The whole content of a regular file (or FIFO). Throws InvalidInput "<path>: cannot open file: ...",
/// "<path>: is a directory, not a file" or "<path>: is not a regular file".
std::string readWholeFile(const std::string& path);

}  // namespace carpus::detail

// Small file helpers shared by the readers and writers (internal).
#pragma once

#include <string>
#include <string_view>

namespace carpus::detail {

/// Extension of `path` including the dot, lower-case; "" when there is none (a dot in a folder name
/// does not count).
std::string lowerExtension(const std::string& path);

/// The whole content of a regular file (or FIFO). Throws InvalidInput "<path>: cannot open file: ...",
/// "<path>: is a directory, not a file" or "<path>: is not a regular file".
std::string readWholeFile(const std::string& path);

/// Parses a whole token as a double (std::from_chars, a leading '+' allowed); overflow gives +-inf and
/// underflow 0, as strtod. False when the token is not exactly one number.
bool parseDouble(std::string_view s, double& v);

}  // namespace carpus::detail

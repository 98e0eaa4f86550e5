// carpus error types and result status, shared by every layer.
// Bad input throws InvalidInput with a message naming the file/element, the value and the expectation;
// numerical outcomes come back as a Status in a result struct (Eigen's words).
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace carpus {

/// Thrown for input that violates a documented precondition (malformed file, NaN, bad topology, ...).
class InvalidInput : public std::runtime_error {
 public:
  explicit InvalidInput(const std::string& message) : std::runtime_error(message) {}
};

/// Thrown when an internal invariant fails (a bug in carpus, never the user's input).
class InternalError : public std::logic_error {
 public:
  explicit InternalError(const std::string& message) : std::logic_error(message) {}
};

/// Outcome of an iterative numerical routine.
enum class Status { Success, NoConvergence, NumericalIssue, InvalidInput };

inline const char* toString(Status s) {
  switch (s) {
    case Status::Success: return "Success";
    case Status::NoConvergence: return "NoConvergence";
    case Status::NumericalIssue: return "NumericalIssue";
    case Status::InvalidInput: return "InvalidInput";
  }
  return "Unknown";
}

namespace detail {
template <typename... Args>
std::string concat(const Args&... args) {
  std::ostringstream os;
  os.precision(17);
  (os << ... << args);
  return os.str();
}
}  // namespace detail

}  // namespace carpus

/// Throws carpus::InvalidInput with the streamed arguments as message.
#define CARPUS_THROW_INPUT(...) throw ::carpus::InvalidInput(::carpus::detail::concat(__VA_ARGS__))

/// Internal invariant: throws carpus::InternalError with file:line and the streamed message
/// arguments (at least one) when `cond` fails.
#define CARPUS_ASSERT(cond, ...)                                                                   \
  do {                                                                                             \
    if (!(cond))                                                                                   \
      throw ::carpus::InternalError(::carpus::detail::concat(__FILE__, ":", __LINE__, ": ", #cond, \
                                                             " failed: ", __VA_ARGS__));           \
  } while (0)

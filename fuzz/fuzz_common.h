// Shared by the carpus libFuzzer targets: every parser must either return or throw
// carpus::InvalidInput. Any other exception (std::out_of_range from a stray .at(), InternalError,
// std::bad_alloc from an unchecked count, ...) is a bug and aborts, so libFuzzer reports it like a
// crash; ASan/UBSan reports abort anyway.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <string_view>

#include "carpus/surface/error.h"

namespace carpus::fuzz {

inline std::string_view asView(const uint8_t* data, size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

/// Runs `parse`; InvalidInput is the expected outcome for bad input, anything else aborts.
template <typename F>
void expectCleanFailure(F&& parse) {
  try {
    parse();
  } catch (const carpus::InvalidInput&) {
    // clean rejection
  } catch (const std::exception& e) {
    std::fprintf(stderr, "carpus fuzz: unexpected exception (not InvalidInput): %s\n", e.what());
    std::abort();
  } catch (...) {
    std::fprintf(stderr, "carpus fuzz: unexpected non-std exception\n");
    std::abort();
  }
}

}  // namespace carpus::fuzz

// Process-wide allocator tuning for programs built on carpus (the carpus tool, the benchmarks).
#pragma once

namespace carpus {

/// Tunes the C library's allocator, for the whole process, to carpus's workload: all blocks, however
/// large, come from the heap instead of fresh memory mappings, and up to 256 MB of freed memory stays
/// with the process instead of going back to the system. The first call also grows the heap by 192 MB
/// of untouched virtual memory advised for transparent huge pages, so that blocks carved from it fault
/// in 2 MB at a time (a dense fit: 31k page faults -> 2k). A fit builds and factorises a new sparse
/// system in every iteration (CHOLMOD allocates its own factor and workspace each time); without this,
/// each one faults in fresh pages (docs/fit.md: dense real-bone fits about 15% slower). Meant for a program's main(),
/// not for library code: the cost is that the process keeps its peak memory. glibc only: false
/// elsewhere, and where another allocator stands in for glibc's (AddressSanitizer's ignores it).
bool retainFreedMemory();

}  // namespace carpus

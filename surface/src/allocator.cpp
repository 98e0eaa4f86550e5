#include "carpus/surface/allocator.h"

#include <cstdlib>  // defines __GLIBC__ on glibc systems

#if defined(__GLIBC__)
#include <malloc.h>
#include <sys/mman.h>

#include <cstdint>
#endif

namespace carpus {

#if defined(__GLIBC__)
namespace {

// Grows the heap once by kReserve (virtual memory: nothing is touched) and asks the kernel for
// transparent huge pages on it, then frees it; the retained top of the heap keeps the advice, so
// the blocks later carved from it fault in 2 MB at a time instead of 4 kB. Where page faults are
// slow (9 us per 4 kB page on the machine of docs/benchmarks.md) a dense fit faulted in ~120 MB
// page by page: 31k faults, a tenth of its time. A kernel without THP (or with THP off) ignores it.
void adviseHugePagesOnHeap() {
  constexpr std::size_t kReserve = std::size_t(192) << 20, kHuge = std::size_t(2) << 20;
  void* p = std::malloc(kReserve);
  if (!p) return;
  const std::uintptr_t begin = (reinterpret_cast<std::uintptr_t>(p) + kHuge - 1) & ~(kHuge - 1);
  const std::uintptr_t end = (reinterpret_cast<std::uintptr_t>(p) + kReserve) & ~(kHuge - 1);
  if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
  std::free(p);
}

}  // namespace
#endif

bool retainFreedMemory() {
#if defined(__GLIBC__)
  // 32 MB is the largest mmap threshold glibc accepts on 64-bit systems (HEAP_MAX_SIZE / 2). Setting
  // either value also turns off glibc's dynamic adjustment of both.
  const bool mmapSet = mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1;
  const bool trimSet = mallopt(M_TRIM_THRESHOLD, 256 << 20) == 1;
  // No block gets a mapping of its own, however large: CHOLMOD's supernodal factor of a dense fit's
  // level 3 is above 32 MB, and as a fresh mapping its pages were faulted in again by every
  // factorisation. glibc still maps memory when the heap cannot grow.
  const bool mapsOff = mallopt(M_MMAP_MAX, 0) == 1;
  if (mmapSet && trimSet && mapsOff) {
    static const bool advised = (adviseHugePagesOnHeap(), true);
    (void)advised;
  }
  return mmapSet && trimSet && mapsOff;
#else
  return false;
#endif
}

}  // namespace carpus

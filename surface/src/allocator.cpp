#include "carpus/surface/allocator.h"

#include <cstdlib>  // defines __GLIBC__ on glibc systems

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace carpus {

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
  return mmapSet && trimSet && mapsOff;
#else
  return false;
#endif
}

}  // namespace carpus

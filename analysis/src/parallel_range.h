// Private to the analysis layer: a parallel loop over index ranges on a given number of threads.
#pragma once

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <cstddef>

namespace carpus::analysis::internal {

/// Runs body(begin, end) over [0, n) in chunks of at least `grain` indices on `threads` threads
/// (0 = all cores, 1 = this thread only; also serial when n <= grain). Callers compute each index on
/// its own, so results never depend on the split or the thread count.
template <class F>
void parallelRange(int n, int threads, int grain, F&& body) {
  if (threads == 1 || n <= grain) {
    body(0, n);
    return;
  }
  auto run = [&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, n, static_cast<std::size_t>(grain)),
                      [&](const tbb::blocked_range<int>& r) { body(r.begin(), r.end()); });
  };
  if (threads <= 0) {
    run();
  } else {
    tbb::task_arena arena(threads);
    arena.execute(run);
  }
}

}  // namespace carpus::analysis::internal

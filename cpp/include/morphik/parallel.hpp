// A minimal parallel-for over batch items on a persistent pool of std::threads (no Python, no OpenMP).
//
// Starting a thread costs about 100 us on these machines, as much as a whole 128-sample forward pass, so the
// workers live for the process: they spin briefly after each job (back-to-back calls pay no wake-up) and then
// sleep on a condition variable. The calling thread always works too. A call made while the pool is busy
// (another Python thread, or a nested call) runs on the calling thread alone; a forked child starts a pool of
// its own.
#pragma once
#include <algorithm>
#include <functional>

namespace morphik {

int num_threads();
void set_num_threads(int n);

namespace detail {
// Runs task(c) for c in [0, chunks) on `threads` threads (the caller included); false if the pool is busy.
bool pool_run(long chunks, int threads, const std::function<void(long)>& task);
}  // namespace detail

// Calls fn(i) for i in [0, count), split over threads when the batch is large enough to pay for them; at most
// max_threads threads, the caller included (0: num_threads()). One thread runs fn on the caller alone.
template <class F>
void parallel_for(long count, F&& fn, long min_per_thread = 256, int max_threads = 0) {
  const int cap = max_threads > 0 ? max_threads : num_threads();
  int threads = (int)std::min<long>(cap, std::max<long>(1, count / min_per_thread));
  if (threads > 1) {
    const long chunks = std::min<long>(count, 4L * threads);  // a few chunks per thread: early-stopped work balances
    const long size = (count + chunks - 1) / chunks;
    const std::function<void(long)> task = [&](long c) {
      const long hi = std::min(count, (c + 1) * size);
      for (long i = c * size; i < hi; ++i) fn(i);
    };
    if (detail::pool_run(chunks, threads, task)) return;
  }
  for (long i = 0; i < count; ++i) fn(i);
}

}  // namespace morphik

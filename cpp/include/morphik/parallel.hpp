// A minimal parallel-for over batch items with std::thread (no Python, no OpenMP).
#pragma once
#include <algorithm>
#include <thread>
#include <vector>

namespace morphik {

int num_threads();
void set_num_threads(int n);

// Calls fn(i) for i in [0, count), split over threads when the batch is large enough to pay for them.
template <class F>
void parallel_for(long count, F&& fn, long min_per_thread = 256) {
  int threads = std::min<long>(num_threads(), std::max<long>(1, count / min_per_thread));
  if (threads <= 1) {
    for (long i = 0; i < count; ++i) fn(i);
    return;
  }
  std::vector<std::thread> pool;
  long chunk = (count + threads - 1) / threads;
  for (int t = 0; t < threads; ++t) {
    long lo = t * chunk, hi = std::min(count, lo + chunk);
    if (lo >= hi) break;
    pool.emplace_back([lo, hi, &fn] {
      for (long i = lo; i < hi; ++i) fn(i);
    });
  }
  for (auto& th : pool) th.join();
}

}  // namespace morphik

// episodic/util/parallel_for.h — runs fn(i) for i in [0, n) on a few threads.
//
// Usage:
//   episodic::parallel_for(items.size(), threads, [&](size_t i) { out[i] = work(items[i]); });
//
// The project's one parallel loop over indices (decoding, caching, baselines).
// Items are handed out in order from a shared counter, so fn must be safe to
// call concurrently for different i. The first exception thrown by fn stops
// the hand-out and is rethrown in the caller after all threads have joined.
// threads <= 0 means the number of cores; with one thread (or n <= 1) fn runs
// on the calling thread.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace episodic {

/// threads, or the number of cores when threads <= 0 (at least 1).
inline int resolve_threads(int threads) {
  if (threads > 0) return threads;
  int n = static_cast<int>(std::thread::hardware_concurrency());
  return n > 0 ? n : 1;
}

template <class Fn>
void parallel_for(size_t n, int threads, Fn&& fn) {
  const int t = std::max(1,
                         std::min<int>(resolve_threads(threads), static_cast<int>(std::max<size_t>(n, 1))));
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex mu;
  auto worker = [&] {
    for (;;) {
      if (failed.load()) return;
      size_t i = next.fetch_add(1);
      if (i >= n) return;
      try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mu);
        if (!error) error = std::current_exception();
        failed = true;
        return;
      }
    }
  };
  if (t == 1) {
    worker();
  } else {
    std::vector<std::thread> pool;
    for (int k = 0; k < t; ++k) pool.emplace_back(worker);
    for (auto& th : pool) th.join();
  }
  if (error) std::rethrow_exception(error);
}

}  // namespace episodic

// episodic/eval/parallel.h — a plain parallel loop over indices.
//
// Usage:
//   episodic::eval::parallel_for(n, threads, [&](size_t i) { out[i] = f(i); });
//
// Runs fn(i) for i in [0, n) on `threads` threads (0 = number of cores),
// handing out indices dynamically. The first exception thrown by fn is
// rethrown in the caller after all threads stopped; remaining indices are
// skipped once an exception occurred.
#pragma once

#include <atomic>
#include <cstddef>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace episodic::eval {

inline void parallel_for(size_t n, int threads, const std::function<void(size_t)>& fn) {
  unsigned hw = std::thread::hardware_concurrency();
  size_t nt = threads > 0 ? static_cast<size_t>(threads) : (hw ? hw : 1);
  nt = std::min(nt, n);
  if (nt <= 1) {
    for (size_t i = 0; i < n; ++i) fn(i);
    return;
  }
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex mu;
  std::vector<std::thread> pool;
  for (size_t t = 0; t < nt; ++t)
    pool.emplace_back([&] {
      for (;;) {
        const size_t i = next.fetch_add(1);
        if (i >= n || failed) return;
        try {
          fn(i);
        } catch (...) {
          std::lock_guard<std::mutex> lock(mu);
          if (!error) error = std::current_exception();
          failed = true;
        }
      }
    });
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace episodic::eval

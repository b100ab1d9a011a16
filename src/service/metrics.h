// episodic/service/metrics.h — what `GET /metrics` reports: requests and
// their latency per endpoint, cancelled requests, and the served memory.
//
// Usage:
//   episodic::service::Metrics m;
//   m.record("recall", 200, 0.012);          // endpoint name, status, seconds
//   std::string text = m.text(service);      // Prometheus text format 0.0.4
//
// Latencies fall into fixed buckets (1 ms .. 10 s). Thread-safety: every
// method may be called from any number of threads at once.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>

namespace episodic::service {

class MemoryService;

class Metrics {
 public:
  /// Upper bounds of the latency histogram's buckets, seconds.
  static constexpr std::array<double, 12> kBuckets = {0.001, 0.0025, 0.005, 0.01, 0.025, 0.05,
                                                      0.1,   0.25,   0.5,   1.0,  2.5,   10.0};
  /// One answered request of `endpoint` (a route's name).
  void record(const std::string& endpoint, int status, double seconds);
  /// One request stopped because its client went away.
  void cancelled() { ++cancelled_; }
  /// Everything in Prometheus text, with the memory's gauges when `svc` is
  /// loaded (nullptr while it is still loading).
  std::string text(const MemoryService* svc) const;

 private:
  struct EndpointStats {
    std::map<int, int64_t> by_status;
    std::array<int64_t, kBuckets.size()> buckets{};
    int64_t count = 0;
    double sum = 0;
  };
  mutable std::mutex mu_;
  std::map<std::string, EndpointStats> stats_;
  std::atomic<int64_t> cancelled_{0};
};

}  // namespace episodic::service

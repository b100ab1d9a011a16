#include "service/metrics.h"

#include <cstdio>

#include "service/memory_service.h"

namespace episodic::service {

void Metrics::record(const std::string& endpoint, int status, double seconds) {
  std::lock_guard<std::mutex> lk(mu_);
  EndpointStats& s = stats_[endpoint];
  ++s.by_status[status];
  ++s.count;
  s.sum += seconds;
  for (size_t i = 0; i < kBuckets.size(); ++i)
    if (seconds <= kBuckets[i]) ++s.buckets[i];
}

std::string Metrics::text(const MemoryService* svc) const {
  std::string o;
  auto line = [&](const std::string& s) { o += s + "\n"; };
  line("# HELP episodic_http_requests_total Requests answered, by endpoint and status.");
  line("# TYPE episodic_http_requests_total counter");
  std::lock_guard<std::mutex> lk(mu_);
  for (const auto& [ep, s] : stats_)
    for (const auto& [st, n] : s.by_status)
      line("episodic_http_requests_total{endpoint=\"" + ep + "\",status=\"" + std::to_string(st) + "\"} " +
           std::to_string(n));
  line("# HELP episodic_http_request_duration_seconds Time from routing to the answer, by endpoint.");
  line("# TYPE episodic_http_request_duration_seconds histogram");
  for (const auto& [ep, s] : stats_) {
    for (size_t i = 0; i < kBuckets.size(); ++i) {
      char le[32];
      std::snprintf(le, sizeof le, "%g", kBuckets[i]);
      line("episodic_http_request_duration_seconds_bucket{endpoint=\"" + ep + "\",le=\"" + le + "\"} " +
           std::to_string(s.buckets[i]));
    }
    line("episodic_http_request_duration_seconds_bucket{endpoint=\"" + ep + "\",le=\"+Inf\"} " +
         std::to_string(s.count));
    char sum[64];
    std::snprintf(sum, sizeof sum, "%.6f", s.sum);
    line("episodic_http_request_duration_seconds_sum{endpoint=\"" + ep + "\"} " + sum);
    line("episodic_http_request_duration_seconds_count{endpoint=\"" + ep + "\"} " + std::to_string(s.count));
  }
  line("# HELP episodic_http_cancelled_total Requests stopped because their client went away.");
  line("# TYPE episodic_http_cancelled_total counter");
  line("episodic_http_cancelled_total " + std::to_string(cancelled_.load()));
  if (svc) {
    const MemoryHeader& h = svc->header();
    line("# HELP episodic_memory_episodes Episodes in the served memory.");
    line("# TYPE episodic_memory_episodes gauge");
    line("episodic_memory_episodes " + std::to_string(svc->episodes()));
    line("# HELP episodic_index_bytes Bytes of latents and indexes held in memory.");
    line("# TYPE episodic_index_bytes gauge");
    line("episodic_index_bytes " + std::to_string(svc->index_bytes()));
    line("# HELP episodic_model_info The model the memory was built with.");
    line("# TYPE episodic_model_info gauge");
    line("episodic_model_info{name=\"" + h.model_name + "\",fingerprint=\"" + h.model_fingerprint +
         "\",latent_dim=\"" + std::to_string(h.latent_dim) + "\"} 1");
  }
  return o;
}

}  // namespace episodic::service

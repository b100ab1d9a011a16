// episodic/memory/alerts.h — "tell me when this happens again": newly
// committed episodes checked against a memory's saved queries.
//
// Usage (serve's poller and `watch` do this after each commit):
//   episodic::AlertSet alerts(store.alerts(), store.header());   // once per alerts_seq()
//   for (const episodic::AlertHit& h : alerts.check(latent.data(), e.label, e.robot, e.source))
//     announce(h.name, h.score);                                 // score >= h.min_score
//
// An alert (memory_store.h, Alert) holds its query's latent. AlertSet keeps
// each active alert's latent normalised once, so checking an episode costs
// one normalisation of the episode's latent and then one dot product of
// latent_dim floats per alert: score = cosine(episode, query), the score
// `recall --metric cosine` gives. An alert is announced when score >=
// min_score and the episode is in its scope (label, robot, source prefix;
// empty = any). Alerts encoded by another model (fingerprint other than the
// memory's, e.g. kept from before a re-encode) or of another latent size are
// never checked: they are listed in skipped().
// Thread-safety: an AlertSet is immutable after construction; check() may be
// called from any number of threads.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "memory/memory_store.h"

namespace episodic {

/// One alert an episode matched.
struct AlertHit {
  std::string name;
  float score = 0;       ///< cosine similarity of the episode's latent and the query's
  double min_score = 0;  ///< the alert's threshold (score >= it)
};

class AlertSet {
 public:
  AlertSet() = default;
  /// The alerts of a memory whose header is `header`.
  AlertSet(const std::vector<Alert>& alerts, const MemoryHeader& header);

  /// latent: [latent_dim] of one episode. The alerts it matches, by name.
  std::vector<AlertHit> check(const float* latent, const std::string& label, const std::string& robot,
                              const std::string& source) const;
  /// Alerts that are checked.
  size_t size() const { return entries_.size(); }
  bool empty() const { return entries_.empty(); }
  /// Names of the alerts that are not checked (another model or latent size).
  const std::vector<std::string>& skipped() const { return skipped_; }

 private:
  struct Entry {
    std::string name, label, robot, source_prefix;
    double min_score = 0;
  };
  int64_t dim_ = 0;
  std::vector<Entry> entries_;
  std::vector<float> unit_;  ///< [size(), dim] the queries' latents, unit length
  std::vector<std::string> skipped_;
};

/// {name, min_score, query, created_at, model_fingerprint, scope: {label,
/// robot, source}, active}; active is false for an alert of another model
/// than `header`'s (never checked). No latent.
nlohmann::json alert_json(const Alert& a, const MemoryHeader& header);

}  // namespace episodic

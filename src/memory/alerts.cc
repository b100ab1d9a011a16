#include "memory/alerts.h"

#include <cmath>

#include "memory/latent_index.h"

namespace episodic {

AlertSet::AlertSet(const std::vector<Alert>& alerts, const MemoryHeader& header) : dim_(header.latent_dim) {
  const size_t dim = static_cast<size_t>(dim_);
  for (const Alert& a : alerts) {
    if (a.model_fingerprint != header.model_fingerprint || a.latent.size() != dim) {
      skipped_.push_back(a.name);
      continue;
    }
    unit_.insert(unit_.end(), a.latent.begin(), a.latent.end());
    normalize_rows(unit_.data() + unit_.size() - dim, 1, dim_);
    entries_.push_back({a.name, a.label, a.robot, a.source_prefix, a.min_score});
  }
}

std::vector<AlertHit> AlertSet::check(const float* latent, const std::string& label, const std::string& robot,
                                      const std::string& source) const {
  std::vector<AlertHit> hits;
  if (entries_.empty()) return hits;
  const size_t dim = static_cast<size_t>(dim_);
  double norm = 0;
  for (size_t j = 0; j < dim; ++j) norm += static_cast<double>(latent[j]) * latent[j];
  if (!(norm > 0)) return hits;  // a zero latent is like nothing
  const float inv = static_cast<float>(1.0 / std::sqrt(norm));
  for (size_t i = 0; i < entries_.size(); ++i) {
    const Entry& e = entries_[i];
    if (!e.label.empty() && e.label != label) continue;
    if (!e.robot.empty() && e.robot != robot) continue;
    if (!e.source_prefix.empty() && source.compare(0, e.source_prefix.size(), e.source_prefix) != 0) continue;
    const float* q = unit_.data() + i * dim;
    float dot = 0;
    for (size_t j = 0; j < dim; ++j) dot += q[j] * latent[j];
    const float score = dot * inv;
    if (score >= e.min_score) hits.push_back({e.name, score, e.min_score});
  }
  return hits;
}

nlohmann::json alert_json(const Alert& a, const MemoryHeader& header) {
  return {{"name", a.name},
          {"min_score", a.min_score},
          {"query", a.query},
          {"created_at", a.created_at},
          {"model_fingerprint", a.model_fingerprint},
          {"scope", {{"label", a.label}, {"robot", a.robot}, {"source", a.source_prefix}}},
          {"active", a.model_fingerprint == header.model_fingerprint &&
                         static_cast<int64_t>(a.latent.size()) == header.latent_dim}};
}

}  // namespace episodic

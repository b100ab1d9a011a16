#include "memory/episode_json.h"

namespace episodic {
namespace {

nlohmann::json optional_number(const std::optional<double>& v) {
  return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
}

}  // namespace

nlohmann::json episode_json(const Episode& e) {
  return {{"id", e.id},
          {"label", e.label},
          {"clip_id", e.clip_id},
          {"source", e.source},
          {"split", e.split},
          {"start_s", optional_number(e.start_s)},
          {"end_s", optional_number(e.end_s)},
          {"created_at", e.created_at},
          {"robot", e.robot}};
}

nlohmann::json match_json(const Episode& e, int rank, float score) {
  nlohmann::json j = episode_json(e);
  j["rank"] = rank;
  j["score"] = score;
  return j;
}

nlohmann::json match_json(const Match& m) {
  Episode e;
  e.id = m.id;
  e.label = m.label;
  e.clip_id = m.clip_id;
  e.source = m.source;
  e.split = m.split;
  e.start_s = m.start_s;
  e.end_s = m.end_s;
  e.created_at = m.created_at;
  e.robot = m.robot;
  return match_json(e, m.rank, m.score);
}

nlohmann::json matches_json(const std::vector<Match>& matches) {
  nlohmann::json a = nlohmann::json::array();
  for (const Match& m : matches) a.push_back(match_json(m));
  return a;
}

}  // namespace episodic

// episodic/memory/episode_json.h — an episode and a recall match as JSON,
// the same for every front end (`recall --json`, `watch --json`,
// `memory export --meta`, `act --json`, the service).
//
// Usage:
//   nlohmann::json j = episodic::match_json(match);   // a memory/memory.h Match
//   j["id"], j["label"], j["score"], j["robot"], ...
//
// The fields (docs/memory-schema.md, "Episodes as JSON"): id, label, clip_id,
// source, split, start_s and end_s (null for a whole file), created_at
// (ISO 8601 UTC), robot ("" = unknown); a match adds rank (1-based) and
// score (cosine similarity, or Euclidean distance). A front end may add its
// own fields (the service: url, key_frames; act: frames_read, fps) but writes
// these through here, so they never disagree.
// Thread-safety: pure functions.
#pragma once

#include <nlohmann/json.hpp>

#include <vector>

#include "memory/memory.h"
#include "memory/memory_store.h"

namespace episodic {

/// {id, label, clip_id, source, split, start_s, end_s, created_at, robot}.
nlohmann::json episode_json(const Episode& e);
/// episode_json plus {rank, score}.
nlohmann::json match_json(const Episode& e, int rank, float score);
nlohmann::json match_json(const Match& m);
/// An array of match_json, in order.
nlohmann::json matches_json(const std::vector<Match>& matches);

}  // namespace episodic

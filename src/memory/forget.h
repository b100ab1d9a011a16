// episodic/memory/forget.h — forgetting: retention by age and count,
// merging duplicate episodes, and reclaiming the space.
//
// Usage:
//   episodic::ForgetOptions o;
//   o.older_than = "30d";           // or an ISO 8601 UTC time (prefix): "2026-12-01"
//   o.keep_last = 100;  o.keep_last_per = episodic::ForgetOptions::kPerLabel;
//   o.scope.robot = "arm-2";        // only this robot's episodes are considered
//   episodic::ForgetPlan p = episodic::plan_forget(*episodic::MemorySnapshot::read(store), o);
//   episodic::ForgetStats st = episodic::forget(store, o);   // plans again and removes
//
// Which episodes are forgotten. The scope (ForgetOptions::scope: labels,
// robot, source prefix) says which episodes are considered at all; the
// others are never touched. Within the scope:
// 1. merge_duplicates S: episodes of one source (the same `source`) whose
//    latents have cosine similarity >= S with an earlier kept episode of
//    that source are forgotten; the earliest (created_at, then id) of each
//    group of near-copies is kept. Greedy in time order: each episode is
//    compared with the source's episodes kept so far.
// 2. Retention, over the episodes step 1 kept: an episode is forgotten when
//    it is older than `older_than` (created_at before the cut) and not one
//    of the `keep_last` newest of its label (or robot). The two are keeps:
//    with only older_than every older episode goes; with only keep_last all
//    but the newest keep_last of each group go; with both, the newest
//    keep_last survive however old they are.
// With neither step asked for, every episode of the scope is forgotten
// (`memory forget DB --robot arm-3`); with no scope either, plan_forget
// refuses (Error): forgetting a whole memory is not a default.
//
// forget() removes the plan in one transaction (MemoryStore::remove_batch):
// a process killed during it removes nothing, and every removal is in the
// change log, so `serve`, `watch --recall` and saved HNSW graphs drop the
// episodes without a reload (a graph marks them deleted; hnswlib 0.6.2 has no
// allow_replace_deleted, so dead slots are reclaimed when the graph is
// rebuilt, which happens once they outnumber the live ones;
// memory/searcher.h). After removing, forget() brings the memory's saved HNSW
// graphs up to date and deletes IVF files saved for the old content, so the
// next recall neither rebuilds nor reads stale files. vacuum() then gives the
// space back (SQLite VACUUM; PostgreSQL autovacuum, MemoryStore::vacuum).
// Thread-safety: as MemoryStore (one per thread).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "memory/memory_store.h"
#include "memory/searcher.h"

namespace episodic {

struct ForgetOptions {
  /// Only episodes this passes are considered (labels, robot,
  /// source_prefix; its times, min_score and distinct_sources are not used).
  RecallFilter scope;
  /// Forget episodes recorded before this: a duration back from `now`
  /// ("90m", "12h", "30d", "8w") or an ISO 8601 UTC time or prefix
  /// ("2026-12-01": before that day). "" = no age limit.
  std::string older_than;
  /// Keep the newest N of each group (-1 = no count limit; 0 keeps none).
  int64_t keep_last = -1;
  enum Per { kPerLabel, kPerRobot };
  /// Groups of keep_last: by label or by robot.
  Per keep_last_per = kPerLabel;
  /// Cosine similarity at or above which two episodes of one source are
  /// duplicates (in [-1, 1]; std::nullopt = no merging).
  std::optional<double> merge_duplicates;
  /// The time older_than durations count back from (ISO 8601 UTC; "" = the
  /// current time). For tests and reproducible plans.
  std::string now;
};

/// What a forget removes, and why.
struct ForgetPlan {
  std::vector<int64_t> ids;  ///< to remove, ascending
  int64_t considered = 0;    ///< episodes in the scope
  int64_t duplicates = 0;    ///< of ids, forgotten as near-copies (step 1)
  int64_t retention = 0;     ///< of ids, forgotten by age or count (step 2)
  std::string cut;           ///< older_than as the ISO time compared with ("" = none)
};

/// The episodes `o` forgets from `snapshot`. Error for a bad older_than, a
/// keep_last below -1, a merge_duplicates outside [-1, 1], or nothing to
/// select by.
ForgetPlan plan_forget(const MemorySnapshot& snapshot, const ForgetOptions& o);

struct ForgetStats {
  ForgetPlan plan;
  int64_t removed = 0;  ///< by this call (fewer than plan.ids when another process removed some)
  int64_t episodes_after = 0;
};

/// Plans on a fresh snapshot of `store` and removes the plan in one
/// transaction, then brings the saved index files up to date (see above).
/// Nothing is removed when `dry_run`.
ForgetStats forget(MemoryStore& store, const ForgetOptions& o, bool dry_run = false);

/// "90m", "12h", "30d", "8w" → the ISO 8601 UTC time that long before `now`
/// (ISO, "" = the current time); an ISO time (prefix) is returned as it is.
/// Error naming `what` (e.g. "--older-than") otherwise.
std::string resolve_time_cut(const std::string& text, const std::string& now, const std::string& what);

}  // namespace episodic

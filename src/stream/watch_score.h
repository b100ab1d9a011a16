// episodic/stream/watch_score.h — how well a watched stream was cut and recalled.
//
// Usage:
//   auto truth = episodic::load_truth_folder("data/long");      // stem → clips (data/synth_long.h)
//   episodic::WatchScore s = episodic::score_watched("surprise.db", truth, {});
//   s.boundaries.f1, s.right_class_share
//   episodic::WatchScore off = episodic::score_offline("surprise.db", {});
//
// Boundaries: the true ones are the starts of every clip but the first; the
// predicted ones are the distinct starts and ends of the stored episodes of
// the stream, but its first start and last end. A predicted boundary matches
// at most one true boundary within ±tolerance (closest pairs first);
// precision = matched / predicted, recall = matched / true.
// Recall: each episode's top match (cosine) among the memory's labelled
// episodes of split `memory_split` (the memorised training clips); it is
// right when its label is the class of the true clip the episode overlaps
// most. score_offline() does the same for the labelled episodes of split
// `query_split` (the offline clips), so both sit in one table.
// Torch-free; reads the memory read-only.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "data/synth_long.h"

namespace episodic {

struct BoundaryScore {
  int64_t truth = 0, predicted = 0, matched = 0;
  double precision = 0, recall = 0, f1 = 0;
};

/// One-to-one matching within ±tolerance, closest pairs first.
BoundaryScore score_boundaries(const std::vector<double>& truth, const std::vector<double>& predicted,
                               double tolerance);

struct WatchScoreOptions {
  double tolerance = 0.5;
  std::string memory_split = "train";
  std::string query_split = "validation";
};

struct WatchScore {
  std::string name;     ///< the memory's file stem
  int64_t sources = 0;  ///< streams scored
  int64_t episodes = 0;
  BoundaryScore boundaries;  ///< summed over the streams
  int64_t recalled = 0, right = 0;
  double right_class_share = 0;  ///< right / recalled
};

/// Every <stem>.csv in `folder` (read_synth_long_csv), by stem.
std::map<std::string, std::vector<SynthLongClip>> load_truth_folder(const std::filesystem::path& folder);

/// Scores the episodes of `memory` whose source's file stem has a truth.
/// Throws Error when none has.
WatchScore score_watched(const std::filesystem::path& memory,
                         const std::map<std::string, std::vector<SynthLongClip>>& truth,
                         const WatchScoreOptions& opt);

/// The offline clips' row: labelled episodes of opt.query_split recalled
/// against those of opt.memory_split.
WatchScore score_offline(const std::filesystem::path& memory, const WatchScoreOptions& opt);

}  // namespace episodic

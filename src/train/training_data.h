// episodic/train/training_data.h — the clips a run trains and validates on.
//
// Usage:
//   episodic::TrainingData data = episodic::TrainingData::open(opt, 10, 64);  // cache → split
//   const episodic::ClipSource& src = data.source();
//   data.train_indices();  data.val_indices();  data.describe();
//
// The split: clips whose dataset split is "validation" (or "val") form the
// validation set when there are any; "test" clips are never used. Otherwise a
// fraction `val_fraction` of all clips (at least one, when there are two or
// more) is held out, chosen by `val_seed` alone, so the same dataset always
// yields the same split whatever the training seed. At most `val_max_clips`
// validation clips are scored (the first of a `val_seed` shuffle).
// describe() records what a checkpoint needs to check that a resumed run
// sees the same data (source, clip counts, a fingerprint of the training
// clip ids).
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "train/batch_loader.h"
#include "train/train_options.h"

namespace episodic {

struct DataSplit {
  std::vector<size_t> train;  ///< source positions, ascending
  std::vector<size_t> val;    ///< source positions, in scoring order
};

/// The split rule above. `splits[i]` and `ids[i]` belong to clip i.
DataSplit split_clips(const std::vector<std::string>& splits, const DataOptions& opt);

class TrainingData {
 public:
  /// Opens opt.data.cache, or first builds the cache of opt.data.dataset
  /// (in opt.data.cache when given, else in <parent of RUN_DIR>/cache/<name>-<frames>x<size>).
  /// Throws Error when the cache's frame count or size does not fit the model.
  static TrainingData open(const TrainOptions& opt, int frames, int image_size);
  /// Clips held by `source` (tests); ids, splits and class labels per clip
  /// (labels empty: none known; -1: that clip is unlabelled).
  static TrainingData from_source(std::shared_ptr<const ClipSource> source, std::vector<std::string> ids,
                                  std::vector<std::string> splits, const DataOptions& opt,
                                  std::string description = "memory", std::vector<int> labels = {});

  const ClipSource& source() const { return *source_; }
  const std::vector<size_t>& train_indices() const { return split_.train; }
  const std::vector<size_t>& val_indices() const { return split_.val; }
  /// Class index of each source clip, -1 where unlabelled (size() == source().size()).
  const std::vector<int>& labels() const { return labels_; }
  /// Where it says what the data is (e.g. "cache /path").
  const std::string& description() const { return description_; }
  /// {"source", "clips", "train_clips", "val_clips", "frames", "height", "width",
  ///  "train_fingerprint"}.
  nlohmann::json describe() const;

 private:
  std::shared_ptr<const void> owner_;  ///< keeps the cache open behind source_
  std::shared_ptr<const ClipSource> source_;
  std::vector<std::string> ids_;
  std::vector<int> labels_;
  DataSplit split_;
  std::string description_;
};

}  // namespace episodic

#include "train/training_data.h"

#include <algorithm>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic {

DataSplit split_clips(const std::vector<std::string>& splits, const DataOptions& opt) {
  DataSplit s;
  std::vector<size_t> all, val;
  for (size_t i = 0; i < splits.size(); ++i) {
    if (splits[i] == "test") continue;
    if (splits[i] == "validation" || splits[i] == "val") val.push_back(i);
    else all.push_back(i);
  }
  if (!val.empty()) {
    s.train = all;
    s.val = epoch_permutation(val, opt.val_seed, 0);
  } else {
    auto perm = epoch_permutation(all, opt.val_seed, 0);
    size_t n_val = static_cast<size_t>(opt.val_fraction * static_cast<double>(perm.size()));
    if (opt.val_fraction > 0 && n_val == 0 && perm.size() >= 2) n_val = 1;
    s.val.assign(perm.begin(), perm.begin() + static_cast<std::ptrdiff_t>(n_val));
    s.train.assign(perm.begin() + static_cast<std::ptrdiff_t>(n_val), perm.end());
    std::sort(s.train.begin(), s.train.end());
  }
  if (opt.val_max_clips >= 0 && s.val.size() > static_cast<size_t>(opt.val_max_clips))
    s.val.resize(static_cast<size_t>(opt.val_max_clips));
  return s;
}

TrainingData TrainingData::from_source(std::shared_ptr<const ClipSource> source, std::vector<std::string> ids,
                                       std::vector<std::string> splits, const DataOptions& opt,
                                       std::string description, std::vector<int> labels) {
  EPISODIC_CHECK(ids.size() == source->size() && splits.size() == source->size(),
                 ids.size() << " ids and " << splits.size() << " splits for " << source->size() << " clips");
  EPISODIC_CHECK(labels.empty() || labels.size() == source->size(),
                 labels.size() << " labels for " << source->size() << " clips");
  if (labels.empty()) labels.assign(source->size(), -1);
  TrainingData d;
  d.source_ = std::move(source);
  d.ids_ = std::move(ids);
  d.labels_ = std::move(labels);
  d.split_ = split_clips(splits, opt);
  d.description_ = std::move(description);
  if (d.split_.train.empty())
    throw Error("no training clips in " + d.description_ + " (" + std::to_string(d.source_->size()) +
                " clips, " + std::to_string(d.split_.val.size()) + " for validation)");
  return d;
}

nlohmann::json TrainingData::describe() const {
  uint64_t h = fnv1a64(nullptr, 0);
  for (size_t i : split_.train) h = fnv1a64(ids_[i].data(), ids_[i].size() + 1, h);
  return {
      {"source", description_},         {"clips", source_->size()},     {"train_clips", split_.train.size()},
      {"val_clips", split_.val.size()}, {"frames", source_->frames()},  {"height", source_->height()},
      {"width", source_->width()},      {"train_fingerprint", hex64(h)}};
}

}  // namespace episodic

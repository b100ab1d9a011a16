#include "eval/clip_set.h"

#include <cmath>

#include "util/error.h"

namespace episodic::eval {

std::vector<int> ClipSet::labels() const {
  std::vector<int> out(size());
  for (size_t i = 0; i < size(); ++i) out[i] = label(i);
  return out;
}

void InMemoryClipSet::add(std::string id, int label, Clip clip) {
  if (label < 0 || label >= static_cast<int>(classes_.size()))
    throw Error("clip '" + id + "': label " + std::to_string(label) + " outside 0.." +
                std::to_string(static_cast<int>(classes_.size()) - 1));
  ids_.push_back(std::move(id));
  labels_.push_back(label);
  clips_.push_back(std::move(clip));
}

ClipSubset::ClipSubset(const ClipSet& parent, std::vector<size_t> indices)
    : parent_(parent), indices_(std::move(indices)) {
  for (size_t i : indices_)
    EPISODIC_CHECK(i < parent_.size(), "index " << i << " outside a set of " << parent_.size());
}

std::vector<int> equidistant_frames(int available, int frames) {
  std::vector<int> out;
  if (available <= 0 || frames <= 0) return out;
  if (frames >= available || frames == 1) {
    for (int i = 0; i < std::min(frames, available); ++i) out.push_back(frames == 1 ? 0 : i);
    return out;
  }
  for (int k = 0; k < frames; ++k)
    out.push_back(static_cast<int>(std::lround(static_cast<double>(k) * (available - 1) / (frames - 1))));
  return out;
}

}  // namespace episodic::eval

// episodic/train/test_clips.h — a small synthetic clip set for the training
// tests: a coloured square moving in a straight line over a plain background,
// different per clip, fully determined by (clip index, seed).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "train/batch_loader.h"
#include "train/training_data.h"

namespace episodic::testing {

/// `n` clips of `frames` frames of size×size.
std::shared_ptr<MemoryClipSource> moving_square_clips(int n, int frames, int size, uint64_t seed);

/// The clips above as TrainingData (no dataset split: validation held out by
/// `opt.val_fraction`), labelled by the square's horizontal step (class
/// dx + 2 of 5); `labelled` false: no labels.
TrainingData moving_square_data(int n, int frames, int size, uint64_t seed, const DataOptions& opt,
                                bool labelled = true);

}  // namespace episodic::testing

// episodic/eval/test_clips.h — a tiny labelled clip set for the eval tests.
//
// Usage:
//   auto set = episodic::eval::test_clips::moving_squares(4, 6, 32, 1);  // 4 classes × 6 clips
//
// Class c moves a bright square in direction c (right, left, down, up, and
// diagonals beyond 4) over a noisy dark background; start position, colour
// and noise are drawn from the seed. 10 frames of size × size.
#pragma once

#include <cstdint>

#include "eval/clip_set.h"

namespace episodic::eval::test_clips {

InMemoryClipSet moving_squares(int classes, int clips_per_class, int size, uint64_t seed, int frames = 10);

}  // namespace episodic::eval::test_clips

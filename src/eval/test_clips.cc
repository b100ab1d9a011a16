#include "eval/test_clips.h"

#include <algorithm>
#include <random>
#include <string>

namespace episodic::eval::test_clips {

InMemoryClipSet moving_squares(int classes, int clips_per_class, int size, uint64_t seed, int frames) {
  static const int kDir[8][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}, {1, 1}, {-1, -1}, {1, -1}, {-1, 1}};
  std::vector<std::string> names;
  for (int c = 0; c < classes; ++c) names.push_back("direction " + std::to_string(c));
  InMemoryClipSet set(names);
  std::mt19937 rng(static_cast<uint32_t>(seed));
  std::uniform_int_distribution<int> noise(0, 30), colour(150, 255);
  const int sq = std::max(3, size / 5), step = std::max(1, size / 16);
  for (int i = 0; i < clips_per_class; ++i)
    for (int c = 0; c < classes; ++c) {
      Clip clip;
      clip.frames = frames;
      clip.height = clip.width = size;
      clip.rgb.resize(static_cast<size_t>(frames) * size * size * 3);
      for (int t = 0; t < frames; ++t) clip.source_frame_index.push_back(t);
      const int dx = kDir[c % 8][0], dy = kDir[c % 8][1];
      const int span = step * (frames - 1);
      std::uniform_int_distribution<int> pos(span / 2, std::max(span / 2, size - sq - span / 2 - 1));
      const int cx0 = pos(rng) - dx * span / 2, cy0 = pos(rng) - dy * span / 2;
      const uint8_t col[3] = {static_cast<uint8_t>(colour(rng)), static_cast<uint8_t>(colour(rng)),
                              static_cast<uint8_t>(colour(rng))};
      for (int t = 0; t < frames; ++t) {
        uint8_t* f = clip.frame(t);
        for (int p = 0; p < size * size * 3; ++p) f[p] = static_cast<uint8_t>(noise(rng));
        const int x0 = cx0 + dx * step * t, y0 = cy0 + dy * step * t;
        for (int y = std::max(0, y0); y < std::min(size, y0 + sq); ++y)
          for (int x = std::max(0, x0); x < std::min(size, x0 + sq); ++x)
            for (int ch = 0; ch < 3; ++ch) f[(y * size + x) * 3 + ch] = col[ch];
      }
      set.add("c" + std::to_string(c) + "-" + std::to_string(i), c, std::move(clip));
    }
  return set;
}

}  // namespace episodic::eval::test_clips

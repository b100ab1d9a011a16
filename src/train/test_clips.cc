#include "train/test_clips.h"

#include <algorithm>

namespace episodic::testing {

namespace {
// One clip's square: where it starts, its step, its colours.
struct Square {
  int x0, y0, dx, dy;
  uint8_t bg[3], fg[3];
};

Square square(int i, int size, uint64_t seed) {
  uint64_t r = mix_seed(seed, static_cast<uint64_t>(i));
  auto next = [&r](int mod) {
    r = mix_seed(r, 1);
    return static_cast<int>(r % static_cast<uint64_t>(mod));
  };
  const int side = std::max(2, size / 4);
  Square q{};
  q.x0 = next(size - side);
  q.y0 = next(size - side);
  q.dx = next(5) - 2;
  q.dy = next(5) - 2;
  for (auto& c : q.bg) c = uint8_t(next(80));
  for (auto& c : q.fg) c = uint8_t(150 + next(100));
  return q;
}
}  // namespace

std::shared_ptr<MemoryClipSource> moving_square_clips(int n, int frames, int size, uint64_t seed) {
  auto src = std::make_shared<MemoryClipSource>(frames, size, size);
  for (int i = 0; i < n; ++i) {
    const Square q = square(i, size, seed);
    const int side = std::max(2, size / 4);
    const int x0 = q.x0, y0 = q.y0, dx = q.dx, dy = q.dy;
    const uint8_t *bg = q.bg, *fg = q.fg;
    std::vector<uint8_t> rgb(src->clip_bytes());
    for (int t = 0; t < frames; ++t) {
      const int x = std::clamp(x0 + dx * t, 0, size - side), y = std::clamp(y0 + dy * t, 0, size - side);
      for (int yy = 0; yy < size; ++yy)
        for (int xx = 0; xx < size; ++xx) {
          const bool in = xx >= x && xx < x + side && yy >= y && yy < y + side;
          uint8_t* p = rgb.data() + ((static_cast<size_t>(t) * size + yy) * size + xx) * 3;
          for (int c = 0; c < 3; ++c) p[c] = in ? fg[c] : bg[c];
        }
    }
    src->add(std::move(rgb));
  }
  return src;
}

TrainingData moving_square_data(int n, int frames, int size, uint64_t seed, const DataOptions& opt,
                                bool labelled) {
  auto src = moving_square_clips(n, frames, size, seed);
  std::vector<std::string> ids, splits(static_cast<size_t>(n));
  std::vector<int> labels;
  for (int i = 0; i < n; ++i) {
    ids.push_back("square-" + std::to_string(i));
    if (labelled) labels.push_back(square(i, size, seed).dx + 2);
  }
  return TrainingData::from_source(src, std::move(ids), std::move(splits), opt,
                                   "moving squares (" + std::to_string(n) + " clips)", std::move(labels));
}

}  // namespace episodic::testing

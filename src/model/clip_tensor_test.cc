#include "model/clip_tensor.h"

#include <gtest/gtest.h>

#include "util/error.h"

namespace episodic {
namespace {

Clip make_clip(int t, int h, int w) {
  Clip c;
  c.frames = t;
  c.height = h;
  c.width = w;
  c.rgb.resize(static_cast<size_t>(t) * h * w * 3);
  for (size_t i = 0; i < c.rgb.size(); ++i) c.rgb[i] = static_cast<uint8_t>((i * 37) % 256);
  for (int i = 0; i < t; ++i) c.source_frame_index.push_back(i);
  return c;
}

TEST(ClipTensor, LayoutValuesAndRoundTrip) {
  Clip c = make_clip(3, 4, 5);
  torch::Tensor x = clip_to_tensor(c);
  ASSERT_EQ(x.sizes(), (std::vector<int64_t>{3, 3, 4, 5}));
  // Pixel (t=2, y=1, x=3), channel 1 (green) sits at byte ((2·4+1)·5+3)·3+1.
  const size_t byte = ((2 * 4 + 1) * 5 + 3) * 3 + 1;
  EXPECT_FLOAT_EQ(x[2][1][1][3].item<float>(), c.rgb[byte] / 255.0f);
  Clip back = tensor_to_clip(x);
  EXPECT_EQ(back.rgb, c.rgb);
  EXPECT_EQ(back.frames, 3);
  EXPECT_EQ(back.height, 4);
  EXPECT_EQ(back.width, 5);
}

TEST(ClipTensor, BatchSplitAndErrors) {
  std::vector<Clip> clips = {make_clip(10, 8, 8), make_clip(10, 8, 8)};
  torch::Tensor b = clips_to_batch(clips);
  ASSERT_EQ(b.sizes(), (std::vector<int64_t>{2, 10, 3, 8, 8}));
  auto [in, fut] = split_frames(b, 5);
  EXPECT_EQ(in.size(1), 5);
  EXPECT_EQ(fut.size(1), 5);
  EXPECT_TRUE(torch::equal(fut[1][0], b[1][5]));
  std::vector<Clip> back = batch_to_clips(b);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[1].rgb, clips[1].rgb);
  // Out-of-range values are clamped on the way back.
  Clip sat = tensor_to_clip(torch::full({1, 3, 2, 2}, 1.7));
  EXPECT_EQ(sat.rgb[0], 255);
  clips.push_back(make_clip(10, 8, 9));
  EXPECT_THROW(clips_to_batch(clips), Error);
  Clip bad = make_clip(2, 2, 2);
  bad.rgb.pop_back();
  EXPECT_THROW(clip_to_tensor(bad), Error);
}

}  // namespace
}  // namespace episodic

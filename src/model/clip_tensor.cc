#include "model/clip_tensor.h"

#include <string>

#include "util/error.h"

namespace episodic {

torch::Tensor clip_to_tensor(const Clip& clip) {
  const size_t expect = static_cast<size_t>(clip.frames) * clip.frame_bytes();
  if (clip.frames < 1 || clip.height < 1 || clip.width < 1 || clip.rgb.size() != expect) {
    throw Error("clip of " + std::to_string(clip.frames) + " frames of " + std::to_string(clip.width) + "x" +
                std::to_string(clip.height) + " holds " + std::to_string(clip.rgb.size()) +
                " bytes, expected " + std::to_string(expect));
  }
  torch::Tensor bytes = torch::from_blob(const_cast<uint8_t*>(clip.rgb.data()),
                                         {clip.frames, clip.height, clip.width, 3}, torch::kUInt8);
  return bytes.permute({0, 3, 1, 2}).to(torch::kFloat).div_(255.0f).contiguous();
}

torch::Tensor clip_to_tensor(const Clip& clip, int first, int count) {
  if (first < 0 || count < 0 || first + count > clip.frames)
    throw Error("frames [" + std::to_string(first) + ", " + std::to_string(first + count) + ") of a " +
                std::to_string(clip.frames) + "-frame clip");
  return clip_to_tensor(clip).slice(0, first, first + count).contiguous();
}

torch::Tensor bytes_to_batch(const uint8_t* rgb, int64_t b, int64_t t, int64_t h, int64_t w,
                             const torch::Device& device) {
  auto u8 = torch::from_blob(const_cast<uint8_t*>(rgb), {b, t, h, w, 3}, torch::kUInt8);
  return u8.to(device).permute({0, 1, 4, 2, 3}).to(torch::kFloat32).div_(255.0).contiguous();
}

Clip tensor_to_clip(const torch::Tensor& frames) {
  EPISODIC_CHECK(frames.dim() == 4 && frames.size(1) == 3,
                 "frames must be [T, 3, H, W], got " << frames.sizes());
  torch::Tensor b = frames.detach()
                        .to(torch::kCPU, torch::kFloat)
                        .clamp(0.0, 1.0)
                        .mul(255.0)
                        .round()
                        .to(torch::kUInt8)
                        .permute({0, 2, 3, 1})
                        .contiguous();
  Clip c;
  c.frames = static_cast<int>(b.size(0));
  c.height = static_cast<int>(b.size(1));
  c.width = static_cast<int>(b.size(2));
  c.rgb.assign(b.data_ptr<uint8_t>(), b.data_ptr<uint8_t>() + b.numel());
  for (int t = 0; t < c.frames; ++t) c.source_frame_index.push_back(t);
  return c;
}

torch::Tensor clips_to_batch(const std::vector<Clip>& clips) {
  if (clips.empty()) throw Error("clips_to_batch: no clips");
  std::vector<torch::Tensor> ts;
  ts.reserve(clips.size());
  for (size_t i = 0; i < clips.size(); ++i) {
    const Clip& c = clips[i];
    if (c.frames != clips[0].frames || c.height != clips[0].height || c.width != clips[0].width) {
      throw Error("clip " + std::to_string(i) + " is " + std::to_string(c.frames) + " frames of " +
                  std::to_string(c.width) + "x" + std::to_string(c.height) + ", clip 0 is " +
                  std::to_string(clips[0].frames) + " frames of " + std::to_string(clips[0].width) + "x" +
                  std::to_string(clips[0].height) + " (a batch needs equal sizes)");
    }
    ts.push_back(clip_to_tensor(c));
  }
  return torch::stack(ts, 0);
}

std::pair<torch::Tensor, torch::Tensor> split_frames(const torch::Tensor& batch, int64_t first) {
  EPISODIC_CHECK(batch.dim() == 5, "batch must be [B, T, C, H, W], got " << batch.sizes());
  EPISODIC_CHECK(first >= 1 && first < batch.size(1),
                 "cannot split " << batch.size(1) << " frames after frame " << first);
  return {batch.narrow(1, 0, first), batch.narrow(1, first, batch.size(1) - first)};
}

std::vector<Clip> batch_to_clips(const torch::Tensor& batch) {
  EPISODIC_CHECK(batch.dim() == 5, "batch must be [B, T, C, H, W], got " << batch.sizes());
  std::vector<Clip> out;
  for (int64_t b = 0; b < batch.size(0); ++b) out.push_back(tensor_to_clip(batch[b]));
  return out;
}

}  // namespace episodic

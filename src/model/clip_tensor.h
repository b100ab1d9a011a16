// episodic/model/clip_tensor.h — between video/clip.h `Clip` (uint8 RGB,
// [T, H, W, 3]) and the model's float tensors ([T, C, H, W] in [0, 1]).
//
// Usage:
//   torch::Tensor x = episodic::clip_to_tensor(clip);            // [T, 3, H, W]
//   torch::Tensor in = episodic::clip_to_tensor(clip, 0, 5);     // frames [0, 5)
//   torch::Tensor batch = episodic::clips_to_batch(clips);       // [B, T, 3, H, W]
//   auto [in, future] = episodic::split_frames(batch, 5);        // [B,5,..], [B,T-5,..]
//   episodic::Clip back = episodic::tensor_to_clip(recon[0]);    // for PNGs
//
// Contract: v = byte / 255 exactly; the way back rounds to the nearest byte
// after clamping to [0, 1], so tensor_to_clip(clip_to_tensor(c)) == c.
// Tensors are made on the CPU as float32 (move them with .to(device)), except
// by bytes_to_batch, which converts on the target device. This is the one
// place where frames cross between bytes and floats (training, memory, eval).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <utility>
#include <vector>

#include "video/clip.h"

namespace episodic {

/// clip (T×H×W×3 uint8 RGB) → [T, 3, H, W] float32 in [0, 1].
/// Throws episodic::Error when clip.rgb does not hold T·H·W·3 bytes.
torch::Tensor clip_to_tensor(const Clip& clip);

/// Frames [first, first + count) of `clip` → [count, 3, H, W] float32 in
/// [0, 1]. Throws episodic::Error when the range is outside the clip.
torch::Tensor clip_to_tensor(const Clip& clip, int first, int count);

/// rgb: B·T·H·W·3 bytes, [B, T, H, W, 3] → [B, T, 3, H, W] float32 in [0, 1]
/// on `device`, converted there (only bytes cross to an accelerator). `rgb`
/// must stay alive until the call returns.
torch::Tensor bytes_to_batch(const uint8_t* rgb, int64_t b, int64_t t, int64_t h, int64_t w,
                             const torch::Device& device);

/// frames: [T, 3, H, W] (any float dtype / device; values clamped to [0, 1])
/// → Clip with source_frame_index 0..T-1.
Clip tensor_to_clip(const torch::Tensor& frames);

/// Clips of equal T, H, W → [B, T, 3, H, W] float32 in [0, 1]. Throws
/// episodic::Error naming the first clip whose size differs.
torch::Tensor clips_to_batch(const std::vector<Clip>& clips);

/// batch: [B, T, C, H, W] → ([B, first, ...], [B, T - first, ...]) views:
/// the encoder's input frames and the future frames for D_p.
std::pair<torch::Tensor, torch::Tensor> split_frames(const torch::Tensor& batch, int64_t first);

/// [B, T, C, H, W] → B clips (the inverse of clips_to_batch).
std::vector<Clip> batch_to_clips(const torch::Tensor& batch);

}  // namespace episodic

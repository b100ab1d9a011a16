// episodic/memory/frames_output.h — reconstructed and predicted frames as
// pictures, animations and PSNR.
//
// Usage:
//   episodic::FramesResult r = episodic::write_frames_output(
//       "out/", "reconstruction", recon, recon_float, truth ? &*truth : nullptr, context);
//   r.psnr  // per frame, 10·log10(1/MSE) on [0,1], empty without ground truth
//
// Writes into `dir` (created): <name>.png — a strip of the frames beside the
// ground truth row when known, frames scaled up for viewing; <name>.webm — the
// frames as a short VP9 animation (4 frames/s); <name>-<t>.png — each frame at
// its size; <name>.json — PSNR per frame and its mean (when ground truth).
// Every file is written atomically.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "video/clip.h"

namespace episodic {

struct FramesResult {
  std::vector<double> psnr;                  ///< per frame; empty without truth
  std::vector<std::filesystem::path> files;  ///< what was written
};

/// frames: the decoder output as a Clip [T, H, W, 3]; as_float: the same,
/// [T, C, H, W] float in [0,1] (for PSNR); truth: [T, H, W, 3] or null.
FramesResult write_frames_output(const std::filesystem::path& dir, const std::string& name,
                                 const Clip& frames, const torch::Tensor& as_float, const Clip* truth,
                                 const std::string& caption);

/// Frames [t0, t0+count) of a clip.
Clip clip_range(const Clip& clip, int t0, int count);

}  // namespace episodic

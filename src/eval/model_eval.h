// episodic/eval/model_eval.h — what needs the trained network: latents and PSNR.
//
// Usage:
//   episodic::Checkpoint ck = episodic::load_checkpoint("run/ckpt.pt");
//   cv::Mat z = episodic::eval::encode_latents(ck.model, clips, {});       // [N, latent_dim]
//   auto q = episodic::eval::evaluate_psnr(ck.model, clips, {});           // per frame position
//
// Clips are converted to [B, T, 3, H, W] float32 in [0,1] (v = byte/255);
// a clip whose frame size differs from the model's image_size is resized
// (area averaging) first, and says so through `resized`. The model runs in
// eval() mode (deterministic: no dropout, no latent noise), without
// gradients, in batches.
#pragma once

#include <opencv2/core.hpp>

#include <string>
#include <vector>

#include "eval/clip_set.h"
#include "eval/psnr.h"
#include "model/composite_model.h"

namespace episodic::eval {

struct ModelEvalOptions {
  int batch_size = 16;
  torch::Device device = torch::kCPU;
  int examples = 4;  ///< clips kept for the example grids (evaluate_psnr)
};

/// Latents of every clip: [N, latent_dim] CV_32F. Clips need at least
/// frames_in frames. `resized` (optional) counts clips that were resized.
cv::Mat encode_latents(CompositeModel& model, const ClipSet& clips, const ModelEvalOptions& opt,
                       int64_t* resized = nullptr);

/// PSNR per frame position on clips with at least frames_in + frames_out
/// frames (shorter clips → episodic::Error naming the clip).
PsnrResult evaluate_psnr(CompositeModel& model, const ClipSet& clips, const ModelEvalOptions& opt);

}  // namespace episodic::eval

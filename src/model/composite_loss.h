// episodic/model/composite_loss.h — the training loss of the composite
// network: (1-η)·MSE + η·GDL over the reconstructed and the predicted frames.
//
// Usage:
//   auto out = model->forward(frames_in);                      // composite_model.h
//   episodic::LossParts l = episodic::composite_loss(out, frames_in, frames_future,
//                                                    episodic::LossOptions().eta(0.4));
//   l.total.backward();
//
// Shapes: targets are [B, T, C, H, W] float32 in [0,1], T = frames_in for the
// reconstruction and frames_out for the prediction. Pure function of its
// inputs; thread-safe.
#pragma once

#include <torch/torch.h>

#include "model/composite_model.h"

namespace episodic {

struct LossOptions {
  TORCH_ARG(double, eta) = 0.4;  ///< weight of the gradient difference loss
  /// Exponent α of the gradient difference loss, mean(| |∂x| − |∂y| |^α).
  TORCH_ARG(double, gdl_alpha) = 2.0;
  /// true: frame losses are summed over the frames (the default and the
  /// paper's); false: averaged over the frames of each decoder.
  TORCH_ARG(bool, sum_frames) = true;
  /// Optional per-pixel weight maps, broadcastable to the targets
  /// ([B, T, 1 or C, H, W]); undefined = uniform 1. They multiply the squared
  /// errors of both terms (the GDL uses the map cropped to the difference
  /// grid), and the means stay plain means over the pixels.
  TORCH_ARG(torch::Tensor, weight_recon) = {};
  TORCH_ARG(torch::Tensor, weight_pred) = {};
  /// Weight of the difference terms when the model emits differences
  /// (decoder_output "frames+diff"): each decoder's loss is its frame loss
  /// plus diff_weight times the same loss (MSE + GDL, unweighted) of its
  /// differences against temporal_differences() of the targets.
  TORCH_ARG(double, diff_weight) = 1.0;
};

struct LossParts {
  torch::Tensor total;  ///< loss_recon + loss_pred (scalar, differentiable)
  torch::Tensor recon;  ///< reconstruction part (scalar)
  torch::Tensor pred;   ///< prediction part (scalar)
  /// The difference terms inside recon / pred (scalars; undefined when the
  /// model emits frames only).
  torch::Tensor recon_diff, pred_diff;
};

/// L = (1-η)·MSE + η·GDL per frame; each frame's MSE and GDL are means over
/// the batch and the pixels; the frame losses are summed over the frames of
/// each decoder (LossOptions::sum_frames) and total = recon + pred.
/// target_in: [B, frames_in, C, H, W]; target_future: [B, frames_out, C, H, W].
LossParts composite_loss(const ModelOutput& out, const torch::Tensor& target_in,
                         const torch::Tensor& target_future, const LossOptions& opt);

}  // namespace episodic

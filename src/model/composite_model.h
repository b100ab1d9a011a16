// episodic/model/composite_model.h — the composite ConvLSTM network of
// "Deep Episodic Memory" (Rothfuss et al. 2018): one encoder, two decoders.
//
// Usage:
//   episodic::ModelOptions opt = episodic::preset("cpu-64");
//   episodic::CompositeModel model(opt);
//   model->eval();                                  // deterministic latents
//   torch::Tensor v = model->encode(frames_in);     // [B, latent_dim]
//   auto out = model->forward(frames_in);           // latent, recon, pred
//   (the training loss: model/composite_loss.h; the options: model/model_options.h)
//
// Shapes: frames are [B, T, C, H, W] float32 in [0,1]; T = opt.frames_in for
// the encoder and both decoders emit opt.frames_in / opt.frames_out frames.
// In eval() mode the network is deterministic (no dropout, no latent noise).
// Design: docs/model.md.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

#include "model/layers.h"
#include "model/model_options.h"

namespace episodic {

struct ModelOutput {
  torch::Tensor latent;  ///< [B, latent_dim], V = [c ; h], before the training noise
  torch::Tensor recon;   ///< [B, frames_in, C, H, W]
  torch::Tensor pred;    ///< [B, frames_out, C, H, W]
  /// decoder_output "frames+diff" only (undefined otherwise): the decoders'
  /// differences, [B, frames_in | frames_out, C, H, W], in diff_scale units.
  torch::Tensor recon_diff, pred_diff;
  double diff_scale = 1.0;  ///< the scale of recon_diff / pred_diff
};

/// diff_scale·(x_t − x_{t−1}) for frames [B, T, C, H, W]; `previous` is the
/// frame before frames[:, 0] ([B, C, H, W]) or undefined (the first
/// difference is then 0, as in the encoder's input).
torch::Tensor temporal_differences(const torch::Tensor& frames, const torch::Tensor& previous, double scale);

/// Per-frame standardisation that keeps the clip's own exposure: for frames
/// [B, T, C, H, W], x̃_{t,c} = (x_{t,c} − μ_{t,c}) / σ_{t,c} · σ̄_c + μ̄_c, with
/// μ, σ over the frame's pixels and μ̄, σ̄ their means over the clip's frames.
/// A gain and offset that drift from frame to frame (or channel by channel:
/// white balance) are removed; the clip's colours stay.
torch::Tensor standardise_frames(const torch::Tensor& frames);

class CompositeModelImpl : public torch::nn::Module {
 public:
  explicit CompositeModelImpl(const ModelOptions& options);

  /// frames: [B, frames_in, C, H, W] float32 in [0,1] → latent [B, latent_dim].
  torch::Tensor encode(const torch::Tensor& frames);
  /// latent: [B, latent_dim] → [B, frames_in, C, H, W] reconstruction
  /// (decoder_input_norm applied first, as in forward()). `context`: the last
  /// frame the encoder read, [B, C, H, W] float32 (context_frame()); required
  /// when the model's decoders read it (ModelOptions::decoder_context), and
  /// must be undefined otherwise (Error either way).
  torch::Tensor decode_reconstruction(const torch::Tensor& latent, const torch::Tensor& context = {});
  /// latent: [B, latent_dim] → [B, frames_out, C, H, W] prediction; `context`
  /// as for decode_reconstruction().
  torch::Tensor decode_prediction(const torch::Tensor& latent, const torch::Tensor& context = {});
  /// What the decoders read beside V for encoder input `frames_in`
  /// [B, frames_in, C, H, W]: its last frame [B, C, H, W] when the model
  /// reads context, an undefined tensor otherwise.
  torch::Tensor context_frame(const torch::Tensor& frames_in) const;
  /// Encoder, noise on V (training only), both decoders (given
  /// context_frame(frames_in) when they read it): encode, then
  /// decode(with_latent_noise(decoder_input(latent)), context_frame(...)).
  ModelOutput forward(const torch::Tensor& frames_in);
  /// What the decoders read for latents [B, latent_dim]: V standardised
  /// (decoder_input_norm "batch"; in training over the batch, which updates
  /// the running statistics), or V itself (its colour state unweighted).
  torch::Tensor decoder_input(const torch::Tensor& latent);
  /// In training, decoder input `v` plus N(0, latent_noise²) (on the CPU
  /// from model_generator()); else `v`.
  torch::Tensor with_latent_noise(const torch::Tensor& v);
  /// Both decoders from decoder input `v` [B, latent_dim] and `context` (as
  /// for decode_reconstruction()): forward()'s outputs but the latent.
  ModelOutput decode(const torch::Tensor& v, const torch::Tensor& context);
  /// The frame channels of a decoder's output (all of it for "frames").
  torch::Tensor frames_of(const torch::Tensor& decoded) const;
  /// decoder_input_norm "batch": the per-dimension mean and variance that
  /// eval mode standardises V with. Training keeps them as running averages
  /// over the training batches, which trail an encoder that is still moving;
  /// this replaces them with those of `latents` ([N, latent_dim], N ≥ 2,
  /// unbiased variance), e.g. V of training clips encoded in eval mode by the
  /// current encoder. No-op for decoder_input_norm "none".
  void set_latent_statistics(const torch::Tensor& mean, const torch::Tensor& var);

  const ModelOptions& options() const { return options_; }

  /// Chooses the execution paths (fused / plain); not stored in checkpoints.
  void set_kernels(const KernelOptions& k);
  const KernelOptions& kernels() const { return kernels_; }

  /// decoder_input_norm "batch": standardises V (no affine parameters).
  torch::nn::BatchNorm1d latent_norm{nullptr};
  Encoder encoder{nullptr};
  Decoder decoder_recon{nullptr};  ///< D_r: reconstructs the input frames
  Decoder decoder_pred{nullptr};   ///< D_p: predicts the future frames

 private:
  ModelOptions options_;
  KernelOptions kernels_;
};
TORCH_MODULE(CompositeModel);

/// Hash of the hyper-parameters and all weights: identifies a trained model
/// (stored with every memory). 16 hex characters.
std::string model_fingerprint(const CompositeModel& model);

}  // namespace episodic

// episodic/model/composite_model.h — the composite ConvLSTM network of
// "Deep Episodic Memory" (Rothfuss et al. 2018): one encoder, two decoders.
//
// Usage:
//   episodic::ModelOptions opt = episodic::preset("cpu-64");
//   episodic::CompositeModel model(opt);
//   model->eval();                                  // deterministic latents
//   torch::Tensor v = model->encode(frames_in);     // [B, latent_dim]
//   auto out = model->forward(frames_in);           // latent, recon, pred
//   auto loss = episodic::composite_loss(out, frames_in, frames_future, {});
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

namespace episodic {

/// Hyper-parameters of one network. Presets are data (see preset()); every
/// checkpoint stores these. Field defaults are the paper network (paper-128).
struct ModelOptions {
  TORCH_ARG(std::string, name) = "paper-128";
  TORCH_ARG(int64_t, channels) = 3;       ///< C of the input frames
  TORCH_ARG(int64_t, image_size) = 128;   ///< H = W
  TORCH_ARG(int64_t, frames_in) = 5;      ///< frames read by the encoder / reconstructed
  TORCH_ARG(int64_t, frames_out) = 5;     ///< frames predicted
  /// Per stage (conv block + ConvLSTM): channels and kernel size, bottom-up.
  TORCH_ARG(std::vector<int64_t>, stage_channels) = std::vector<int64_t>{32, 32, 32, 64, 64};
  TORCH_ARG(std::vector<int64_t>, stage_kernels) = std::vector<int64_t>{5, 5, 3, 3, 3};
  TORCH_ARG(int64_t, fc_units) = 1000;    ///< fc-LSTM units; latent = 2 * fc_units
  TORCH_ARG(double, encoder_dropout) = 0.1;
  TORCH_ARG(double, decoder_dropout) = 0.15;
  TORCH_ARG(double, latent_noise) = 0.1;  ///< σ of N(0,σ²) added to V in training
  TORCH_ARG(double, layer_norm_eps) = 1e-12;
  /// Output activation: "sigmoid" on [0,1] targets (default) or "relu" (compat).
  TORCH_ARG(std::string, output_activation) = "sigmoid";
  /// What the encoder's first convolution reads per frame t: "frames" (the
  /// paper: the C channels of x_t) or "frames+diff" (2C channels: x_t and the
  /// temporal difference x_t − x_{t−1}, zero for the first frame). Applied
  /// inside encode(), so every caller still passes plain frames. The
  /// differences are scaled by diff_scale.
  TORCH_ARG(std::string, encoder_input) = "frames";
  /// What encode() does to its frames first: "none" (the paper) or "frame":
  /// every frame's channels are brought to the clip's average exposure,
  /// standardise_frames(), against lighting drift within a clip (the
  /// differences of a clip whose exposure drifts are otherwise non-zero
  /// everywhere). Applied inside encode(), so memorize / recall need nothing.
  TORCH_ARG(std::string, input_norm) = "none";
  /// What each decoder emits per step: "frames" (the paper: the C channels
  /// of the frame, through output_activation) or "frames+diff": the frame and
  /// its temporal difference diff_scale·(x_t − x_{t−1}) (C more channels of
  /// the same output convolution, linear), a target without the static
  /// background, so the latent must describe the motion. Frames still come out
  /// of decode_reconstruction / decode_prediction and ModelOutput::recon /
  /// pred; the differences come out in ModelOutput::recon_diff / pred_diff.
  TORCH_ARG(std::string, decoder_output) = "frames";
  /// Scale of every temporal difference the network reads or emits (> 0).
  TORCH_ARG(double, diff_scale) = 1.0;
  /// What the decoders do with V first: "none" (the paper: V is their
  /// initial state as it is) or "batch": V is standardised per dimension,
  /// (V − μ)/σ, with the batch's statistics in training and running averages
  /// (buffers, stored in the checkpoint) in eval mode, before the training
  /// noise. The latent itself (encode(), what memories store) is unchanged.
  TORCH_ARG(std::string, decoder_input_norm) = "none";
  /// A coarse colour path past the convolutional stages, g = coarse_grid
  /// (0 = none, the paper). Every convolutional stage ends in a per-sample
  /// layer norm, which removes a frame's overall brightness and colour, so
  /// without it the latent barely holds them and the decoders draw about the
  /// data set's mean frame. With g > 0:
  ///  * the encoder averages each input frame (all encoder_channels) over a
  ///    g×g grid of cells, and a linear layer (`encoder.coarse`) adds those
  ///    C·g·g numbers to the fc layer's output (before its ReLU), the input
  ///    of the top fc-LSTM; the latent is still that LSTM's [c ; h];
  ///  * each decoder maps its top fc-LSTM's output at every step through a
  ///    linear layer (`decoder_*.coarse`) to a decoder_channels × g × g
  ///    image, resizes it bilinearly to H×W and adds it to the output
  ///    convolution before the activation.
  /// image_size must be a multiple of g.
  TORCH_ARG(int64_t, coarse_grid) = 0;
  /// A separate colour state for the coarse path (0 = none: the cells feed the
  /// top fc-LSTM as above). With n > 0 (needs coarse_grid > 0) the cells feed
  /// their own LSTM instead:
  ///  * the encoder maps each frame's cells through `encoder.coarse` (linear,
  ///    C·g·g → n) and a ReLU into a vector LSTM of n units
  ///    (`encoder.colour_lstm`); the motion stack and its top fc-LSTM never
  ///    see them. The latent is both LSTMs' final states,
  ///    V = [c ; h ; w·c_colour ; w·h_colour], w = colour_weight, so
  ///    latent_dim = 2·fc_units + 2·n;
  ///  * each decoder unrolls its own colour LSTM (`decoder_*.colour_lstm`, no
  ///    input) from V's colour part, and `decoder_*.coarse` maps its output
  ///    (n → C_out·g·g) to the coarse image; the top fc-LSTM starts from V's
  ///    first 2·fc_units values as before.
  /// So the colours need no room in the motion state, and the weight w sets
  /// how much they count in every cosine match of V.
  TORCH_ARG(int64_t, colour_units) = 0;
  /// colour_units > 0: the factor w on the colour state in V (> 0). The
  /// decoders read the colour state itself: V's colour part is divided by w
  /// before them (decoder_input_norm "none"), or standardised (with "batch",
  /// which w does not change). So w changes matching only.
  TORCH_ARG(double, colour_weight) = 1.0;

  // (TORCH_ARG leaves the access at private.)
 public:
  int64_t latent_dim() const { return 2 * fc_units() + 2 * colour_units(); }
  /// Channels of the encoder's first convolution (channels or 2·channels).
  int64_t encoder_channels() const { return encoder_input() == "frames+diff" ? 2 * channels() : channels(); }
  /// Channels of each decoder's output convolution (channels or 2·channels).
  int64_t decoder_channels() const { return decoder_output() == "frames+diff" ? 2 * channels() : channels(); }
};

/// Named presets: "paper-128", "cpu-64", "tiny" (and any added later).
/// Throws episodic::Error listing the known names for an unknown one.
ModelOptions preset(const std::string& name);
std::vector<std::string> preset_names();

/// Throws episodic::Error (naming the field, the value and what is allowed)
/// when the options do not describe a buildable network: positive sizes, one
/// kernel per stage, odd kernels, image_size divisible by 2^stages, dropout in
/// [0, 1), output_activation "sigmoid" or "relu".
void validate_options(const ModelOptions& o);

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
  /// (decoder_input_norm applied first, as in forward()).
  torch::Tensor decode_reconstruction(const torch::Tensor& latent);
  /// latent: [B, latent_dim] → [B, frames_out, C, H, W] prediction.
  torch::Tensor decode_prediction(const torch::Tensor& latent);
  /// Encoder, noise on V (training only), both decoders.
  ModelOutput forward(const torch::Tensor& frames_in);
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
  torch::Tensor decoder_input(const torch::Tensor& latent);
  ModelOptions options_;
  KernelOptions kernels_;
};
TORCH_MODULE(CompositeModel);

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

/// Hash of the hyper-parameters and all weights: identifies a trained model
/// (stored with every memory). 16 hex characters.
std::string model_fingerprint(const CompositeModel& model);

}  // namespace episodic

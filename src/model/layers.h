// episodic/model/layers.h — the building blocks of the composite network:
// layer norm over C·H·W, the ConvLSTM cell, the encoder and the decoder.
//
// Usage (normally through CompositeModel, see composite_model.h):
//   episodic::ModelOptions opt = episodic::preset("tiny");
//   episodic::Encoder enc(opt);
//   torch::Tensor v = enc->forward(frames);          // [B, T, C, H, W] → [B, 2F]
//   episodic::Decoder dec(opt);
//   torch::Tensor y = dec->forward(v, opt.frames_in()); // [B, T, C, H, W]
//
// Execution order. Every layer is run over the whole sequence before the next
// layer starts ("layer by layer" rather than "step by step"). Because layer l
// at step t depends only on layer l-1 at step t and on its own state at t-1,
// both orders compute the same function; the layer-by-layer order lets every
// feed-forward convolution and the input half of every ConvLSTM gate
// convolution run once over all T·B frames instead of T times over B.
// Inside a layer, tensors are time-major: [T·B, ...], step t = rows t·B..t·B+B-1.
//
// Parameter names (weight/bias of encoder.down0, encoder.lstm0, ...) are part
// of the checkpoint format and are shared with the Python reference in
// tests/reference/reference_model.py; docs/model.md lists them.
#pragma once

#include <torch/torch.h>

#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

namespace episodic {

struct ModelOptions;

/// How the network is executed (not part of the hyper-parameters, never
/// stored). Every setting computes the same function up to float rounding;
/// the plain settings are the literal textbook ops and serve as reference.
struct KernelOptions {
  /// ConvLSTM gate math and state update in one hand-written pass with its own
  /// backward (fused_ops.h) instead of ~12 separate tensor ops.
  TORCH_ARG(bool, fused_lstm) = true;
  /// Layer norm through ATen's single-pass native layer norm instead of
  /// mean / var / normalise / scale / shift ops.
  TORCH_ARG(bool, fused_layer_norm) = true;
  /// Stride-2 transposed convolutions as one oneDNN convolution on the input
  /// followed by a pixel shuffle (see fused_ops.h), and the 1×1-map fully
  /// connected layers as matrix products, instead of ATen's
  /// slow_conv_transpose2d and im2col convolutions.
  TORCH_ARG(bool, fast_convolutions) = true;
  /// ConvLSTM gate convolution per step over [x_t ; h] with the whole weight
  /// (one convolution of C_in + C input channels) instead of the input half
  /// over all T·B frames at once plus the h half per step. On CPU the per-step
  /// h half (C input channels, batch B) is oneDNN's least efficient shape,
  /// and the joint one runs at a higher FLOP rate (docs/model.md).
  /// Spatial cells in training mode, and in channels-last encoding (below),
  /// where a step's convolution over B frames keeps its output in the cache;
  /// vector cells, and NCHW eval mode, keep the all-steps input half.
  TORCH_ARG(bool, joint_gate_conv) = true;
  /// The encoder on float32 CPU tensors, in encoding and in training: its
  /// convolutional stack runs in channels-last (NHWC) memory, where oneDNN's
  /// convolutions at the paper's shapes reach a higher FLOP rate than in
  /// NCHW (docs/model.md has the figures); the layer norms run over the NHWC
  /// view and the gates through the fused kernel's per-pixel loop, so nothing
  /// is converted back between layers. Every op there has its backward, so
  /// training takes the same path (the Winograd gate convolutions below in
  /// the forward pass, the direct one's gradient in the backward pass); the
  /// decoders stay NCHW. Needs fused_lstm and fused_layer_norm (ignored
  /// otherwise).
  /// Only for networks whose first stage has at least
  /// kChannelsLastMinChannels channels: with fewer, a pixel's channels fill
  /// less than a vector register and the NCHW kernels are as fast or faster
  /// (cpu-64's 16 and small-32's 8: docs/model.md).
  TORCH_ARG(bool, channels_last) = true;
  /// In the channels-last encoder, the 5×5 ConvLSTM gate convolutions by
  /// Winograd's F(4×4, 5×5) (fused_ops.h conv2d_winograd): 6.25× fewer
  /// multiplications; the values agree with the direct convolution to about
  /// 1e-5 relative.
  TORCH_ARG(bool, winograd) = true;

 public:
  static KernelOptions plain() {
    return KernelOptions()
        .fused_lstm(false)
        .fused_layer_norm(false)
        .fast_convolutions(false)
        .joint_gate_conv(false)
        .channels_last(false)
        .winograd(false);
  }
};

/// KernelOptions::channels_last applies from this many first-stage channels
/// (paper-128 has 32).
constexpr int64_t kChannelsLastMinChannels = 32;

/// Layer norm per sample over C·H·W jointly, scale γ and shift β per channel.
class LayerNorm2dImpl : public torch::nn::Module {
 public:
  LayerNorm2dImpl(int64_t channels, double eps);
  /// x: [N, C, H, W] → [N, C, H, W]; a channels-last x (fused) gives a
  /// channels-last result, normalised over the NHWC view in place.
  torch::Tensor forward(const torch::Tensor& x);

  torch::Tensor weight;  ///< γ [C], 1 at init
  torch::Tensor bias;    ///< β [C], 0 at init
  double eps;
  bool fused = true;
};
TORCH_MODULE(LayerNorm2d);

/// A plain convolution / transposed convolution weight holder (no forward of
/// its own: the owning stage decides how it is executed).
class ConvParamsImpl : public torch::nn::Module {
 public:
  /// Conv weight [out, in, k, k]; transposed-conv weight [in, out, k, k].
  ConvParamsImpl(std::vector<int64_t> weight_shape, bool with_bias, int64_t bias_size);
  torch::Tensor weight;
  torch::Tensor bias;  ///< undefined when built without bias
};
TORCH_MODULE(ConvParams);

/// Recurrent state of a ConvLSTM: c and h, [B, C, H, W] (or [B, C] on a 1×1
/// map). Undefined tensors mean the zero state.
struct LstmState {
  torch::Tensor c, h;
};

/// ConvLSTM cell (Shi et al. 2015) without peepholes:
///   z = conv_k([x ; h]) + b,  (i, j, f, o) = split(z)
///   c' = c·σ(f + 1) + σ(i)·tanh(j),  h' = tanh(c')·σ(o).
/// One weight [4·C_out, C_in + C_out, k, k] (input channels first, then h),
/// bias [4·C_out]. C_in = 0 is the decoder's input-less top LSTM. On a 1×1 map
/// with k = 1 it is an ordinary LSTM (vectors [B, C]).
class ConvLSTMCellImpl : public torch::nn::Module {
 public:
  ConvLSTMCellImpl(int64_t in_channels, int64_t out_channels, int64_t kernel);

  struct Result {
    torch::Tensor h_seq;  ///< [T·B, C_out, H, W] (or [T·B, C_out]), time-major
    LstmState last;       ///< state after the last step
  };
  /// x_seq: [T·B, C_in, H, W] time-major (or [T·B, C_in] for a vector cell);
  /// undefined for C_in = 0, then `batch` and `spatial` give B and H×W.
  /// init: undefined tensors = zero state (made on the input's device).
  Result run(const torch::Tensor& x_seq, int64_t steps, int64_t batch, const LstmState& init,
             std::vector<int64_t> spatial = {});

  torch::Tensor weight, bias;
  int64_t in_channels, out_channels, kernel;
  KernelOptions kernels;

 private:
  // The Winograd transforms of the gate weight (whole, and its input half
  // for the first step) for channels-last encoding, made on first use and
  // remade when the weight changes (another tensor, storage or in-place
  // version, as an optimiser step or a checkpoint load makes).
  struct WinogradWeights {
    torch::Tensor source, joint, input;
    const void* data = nullptr;
    int64_t version = -1;
  };
  std::pair<torch::Tensor, torch::Tensor> winograd_weights();
  std::shared_ptr<std::mutex> winograd_mutex_ = std::make_shared<std::mutex>();
  WinogradWeights winograd_;
};
TORCH_MODULE(ConvLSTMCell);

/// E: 5 frames → V = [c ; h] of the top fc-LSTM (then, with colour_units,
/// colour_weight · [c ; h] of the colour LSTM).
class EncoderImpl : public torch::nn::Module {
 public:
  explicit EncoderImpl(const ModelOptions& options);
  /// frames: [B, T, C, H, W] float32 → latent [B, latent_dim]. With
  /// encoder_input "diff", C holds the frames' channels then the
  /// differences': the colour path reads the first, the stack the second.
  torch::Tensor forward(const torch::Tensor& frames);
  void set_kernels(const KernelOptions& k);
  /// Whether forward() runs the stack channels-last on float32 CPU input now
  /// (KernelOptions::channels_last, enough channels; eval or training).
  bool channels_last_encoding() const;

 private:
  int64_t stages_;
  int64_t motion_offset_ = 0;  ///< encoder_input "diff": the stack's channels start here
  double dropout_;
  std::vector<ConvParams> down_;
  std::vector<LayerNorm2d> down_norm_;
  std::vector<ConvLSTMCell> lstm_;
  std::vector<LayerNorm2d> lstm_norm_;
  ConvParams fc_{nullptr};
  ConvLSTMCell fc_lstm_{nullptr};
  int64_t coarse_grid_, colour_units_;
  double colour_weight_;
  /// coarse_grid > 0: g×g cell means → fc units (colour_units 0) or → the
  /// colour LSTM's input (colour_units n > 0).
  torch::nn::Linear coarse_{nullptr};
  ConvLSTMCell colour_lstm_{nullptr};  ///< colour_units > 0: vector LSTM of n units
  KernelOptions kernels_;
  std::vector<int64_t> kernel_sizes_;
};
TORCH_MODULE(Encoder);

/// D_r or D_p: V → T frames. The top fc-LSTM has no input and starts from V;
/// lower ConvLSTMs start from zero; nothing is fed back.
class DecoderImpl : public torch::nn::Module {
 public:
  explicit DecoderImpl(const ModelOptions& options);
  /// latent: [B, latent_dim] → frames [B, steps, C, H, W]; with
  /// decoder_output "frames+diff", [B, steps, 2C, H, W]: the frame
  /// (output_activation) then its difference (linear). With decoder_context
  /// "last-frame", `context` is the last observed frame [B, C, H, W] (in the
  /// space of the targets) and the frames are context + residual (linear);
  /// otherwise `context` must be undefined.
  torch::Tensor forward(const torch::Tensor& latent, int64_t steps, const torch::Tensor& context = {});
  void set_kernels(const KernelOptions& k);

 private:
  int64_t stages_, fc_units_, top_size_;
  double dropout_;
  bool sigmoid_out_;
  int64_t frame_channels_;
  ConvLSTMCell fc_lstm_{nullptr};
  ConvParams fc_{nullptr};  ///< transposed conv 1×1 → top map
  std::vector<ConvLSTMCell> lstm_;
  std::vector<LayerNorm2d> lstm_norm_;
  std::vector<ConvParams> up_;  ///< up_[s]: into stage s (s < stages-1), empty at the top
  std::vector<LayerNorm2d> up_norm_;
  ConvParams out_{nullptr};
  int64_t coarse_grid_, colour_units_;
  /// coarse_grid > 0: top LSTM output (colour_units 0) or colour LSTM output
  /// (colour_units n > 0) → C_out·g·g.
  torch::nn::Linear coarse_{nullptr};
  ConvLSTMCell colour_lstm_{nullptr};  ///< colour_units > 0: no input, starts from V's colour part
  /// decoder_context "last-frame": content path (C → K → K, 3×3, ReLU) and the
  /// residual head ([C_out ; K] → K, 3×3, ReLU → C, 1×1, zero-initialised).
  torch::nn::Conv2d content_in_{nullptr}, content_mid_{nullptr}, head_hidden_{nullptr}, head_out_{nullptr};
  KernelOptions kernels_;
  std::vector<int64_t> kernel_sizes_;
};
TORCH_MODULE(Decoder);

/// Truncated normal N(0, σ²) cut at ±2σ with σ = sqrt(2.6 / (fan_in + fan_out)),
/// the original's initialiser. In place; returns `w`.
torch::Tensor init_truncated_normal(torch::Tensor w, int64_t fan_in, int64_t fan_out);

}  // namespace episodic

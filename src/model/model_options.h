// episodic/model/model_options.h — the hyper-parameters of one network and
// the named presets.
//
// Usage:
//   episodic::ModelOptions opt = episodic::preset("cpu-64").fc_units(128);
//   episodic::validate_options(opt);                 // throws on an unbuildable net
//   int64_t v = opt.latent_dim();                    // 2 * fc_units (+ colour)
//
// Plain data (TORCH_ARG setters, no tensors): code that only reads or writes
// options (the CLI, checkpoint headers, model summaries) includes this header
// and not the network (model/composite_model.h). Thread-safe: presets are
// immutable after the first call.
#pragma once

#include <torch/arg.h>

#include <cstdint>
#include <string>
#include <vector>

namespace episodic {

/// Hyper-parameters of one network. Presets are data (see preset()); every
/// checkpoint stores these. Field defaults are the paper network (paper-128).
struct ModelOptions {
  TORCH_ARG(std::string, name) = "paper-128";
  TORCH_ARG(int64_t, channels) = 3;      ///< C of the input frames
  TORCH_ARG(int64_t, image_size) = 128;  ///< H = W
  TORCH_ARG(int64_t, frames_in) = 5;     ///< frames read by the encoder / reconstructed
  TORCH_ARG(int64_t, frames_out) = 5;    ///< frames predicted
  /// Per stage (conv block + ConvLSTM): channels and kernel size, bottom-up.
  TORCH_ARG(std::vector<int64_t>, stage_channels) = std::vector<int64_t>{32, 32, 32, 64, 64};
  TORCH_ARG(std::vector<int64_t>, stage_kernels) = std::vector<int64_t>{5, 5, 3, 3, 3};
  TORCH_ARG(int64_t, fc_units) = 1000;  ///< fc-LSTM units; latent = 2 * fc_units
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
  /// differences are scaled by diff_scale. "diff": the convolutional
  /// (motion) stack reads only the C channels of the difference, so the
  /// static scene never enters it; the coarse colour path (coarse_grid > 0)
  /// still reads the frames' cell means.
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
  /// What the decoders see besides V: "none" (the paper: V alone) or
  /// "last-frame", the content/motion split of MCnet (Villegas et al., ICLR
  /// 2017): each decoder also reads the last frame the encoder saw, x_last
  /// [B, C, H, W], through a content path of its own (two 3×3 convolutions of
  /// context_channels, `decoder_*.content_in` / `content_mid`), and emits every
  /// frame as x_last + r_t. The residual r_t comes from a head over the
  /// decoder's own output map joined with the content features (`head_hidden`,
  /// 3×3, then `head_out`, 1×1, linear, zero at initialisation): an untrained
  /// decoder copies the last frame, the standard prediction baseline, so
  /// training only has to learn the change and V is free to describe motion
  /// rather than redraw the scene. Frames are linear (no output_activation;
  /// PSNR clips them). Needs decoder_output "frames" and coarse_grid 0 (the
  /// scene's colours come from x_last). Every decode then takes x_last:
  /// forward() uses its input's last frame; decode_reconstruction /
  /// decode_prediction take it as an argument.
  TORCH_ARG(std::string, decoder_context) = "none";
  /// decoder_context "last-frame": channels of the content path and the head.
  TORCH_ARG(int64_t, context_channels) = 16;

  // (TORCH_ARG leaves the access at private.)
 public:
  int64_t latent_dim() const { return 2 * fc_units() + 2 * colour_units(); }
  /// Channels of the encoder's first convolution (channels or 2·channels).
  int64_t encoder_channels() const { return encoder_input() == "frames+diff" ? 2 * channels() : channels(); }
  /// Channels of the frames the coarse colour path averages: those of the
  /// first convolution, but the frames' own with encoder_input "diff".
  int64_t coarse_channels() const { return encoder_input() == "diff" ? channels() : encoder_channels(); }
  /// Channels of each decoder's output convolution (channels or 2·channels).
  int64_t decoder_channels() const { return decoder_output() == "frames+diff" ? 2 * channels() : channels(); }
  /// Whether the decoders read the last observed frame (decoder_context).
  bool decoder_reads_context() const { return decoder_context() != "none"; }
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

/// Options <-> JSON text, the form checkpoints and model summaries carry
/// (stable field names; a field added later is written only when not its
/// default, so older models keep their text and fingerprint; an unknown field
/// is an error naming `context`).
std::string options_to_json(const ModelOptions& o);
ModelOptions options_from_json(const std::string& json, const std::string& context);

}  // namespace episodic

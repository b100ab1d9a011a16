#include "model/layers.h"

#include <cmath>
#include <string>

#include "model/model_options.h"
#include "model/fused_ops.h"
#include "util/error.h"

namespace episodic {

torch::Tensor init_truncated_normal(torch::Tensor w, int64_t fan_in, int64_t fan_out) {
  torch::NoGradGuard ng;
  const double sigma = std::sqrt(2.6 / static_cast<double>(fan_in + fan_out));
  w.normal_(0.0, sigma);
  for (int iter = 0; iter < 20; ++iter) {
    torch::Tensor bad = w.abs() > 2.0 * sigma;
    if (!bad.any().item<bool>()) break;
    w.copy_(torch::where(bad, torch::empty_like(w).normal_(0.0, sigma), w));
  }
  w.clamp_(-2.0 * sigma, 2.0 * sigma);
  return w;
}

// ---------------------------------------------------------------- LayerNorm2d

LayerNorm2dImpl::LayerNorm2dImpl(int64_t channels, double eps_) : eps(eps_) {
  weight = register_parameter("weight", torch::ones({channels}));
  bias = register_parameter("bias", torch::zeros({channels}));
}

torch::Tensor LayerNorm2dImpl::forward(const torch::Tensor& x) {
  EPISODIC_CHECK(x.dim() == 4 && x.size(1) == weight.size(0),
                 "layer norm expects [N, " << weight.size(0) << ", H, W], got " << x.sizes());
  const int64_t c = x.size(1), h = x.size(2), w = x.size(3);
  if (fused && is_channels_last(x)) {
    // [N, H, W, C] is this tensor's memory order: normalise over it as it lies.
    return torch::layer_norm(x.permute({0, 2, 3, 1}), {h, w, c}, weight.expand({h, w, c}),
                             bias.expand({h, w, c}), eps)
        .permute({0, 3, 1, 2});
  }
  if (fused) {
    return torch::layer_norm(x, {c, h, w}, weight.view({c, 1, 1}).expand({c, h, w}),
                             bias.view({c, 1, 1}).expand({c, h, w}), eps);
  }
  torch::Tensor mean = x.mean({1, 2, 3}, /*keepdim=*/true);
  torch::Tensor var = (x - mean).pow(2).mean({1, 2, 3}, true);
  torch::Tensor xn = (x - mean) / torch::sqrt(var + eps);
  return xn * weight.view({1, c, 1, 1}) + bias.view({1, c, 1, 1});
}

// ----------------------------------------------------------------- ConvParams

ConvParamsImpl::ConvParamsImpl(std::vector<int64_t> weight_shape, bool with_bias, int64_t bias_size) {
  weight = register_parameter("weight", torch::empty(weight_shape));
  if (with_bias) bias = register_parameter("bias", torch::zeros({bias_size}));
}

// --------------------------------------------------------------- ConvLSTMCell

ConvLSTMCellImpl::ConvLSTMCellImpl(int64_t in_ch, int64_t out_ch, int64_t k)
    : in_channels(in_ch), out_channels(out_ch), kernel(k) {
  weight = register_parameter("weight", torch::empty({4 * out_ch, in_ch + out_ch, k, k}));
  bias = register_parameter("bias", torch::zeros({4 * out_ch}));
  init_truncated_normal(weight, (in_ch + out_ch) * k * k, 4 * out_ch * k * k);
}

ConvLSTMCellImpl::Result ConvLSTMCellImpl::run(const torch::Tensor& x_seq, int64_t steps, int64_t batch,
                                               const LstmState& init, std::vector<int64_t> spatial) {
  const bool vector_cell = (x_seq.defined() ? x_seq.dim() == 2 : spatial.empty());
  EPISODIC_CHECK(!vector_cell || kernel == 1, "a vector LSTM needs kernel 1, has " << kernel);
  if (x_seq.defined()) {
    EPISODIC_CHECK(x_seq.size(0) == steps * batch && x_seq.size(1) == in_channels,
                   "ConvLSTM input must be [" << steps * batch << ", " << in_channels << ", ...], got "
                                              << x_seq.sizes());
  } else {
    EPISODIC_CHECK(in_channels == 0, "ConvLSTM with " << in_channels << " input channels needs input");
  }
  const int64_t pad = kernel / 2;
  // Channels-last input (the encoder's stack while encoding, layers.h):
  // weights in that format too, so oneDNN does not reorder them per call.
  const bool channels_last = !vector_cell && x_seq.defined() && is_channels_last(x_seq);
  const auto format = channels_last ? torch::MemoryFormat::ChannelsLast : torch::MemoryFormat::Contiguous;
  // Joint in training mode, and when encoding channels-last: there one
  // step's convolution (B frames, whose output stays in the cache) runs about
  // 15 % faster than the input half over all T·B frames at once. Encoding in
  // NCHW keeps the all-steps input half. Either way an eval-mode latent has
  // the same bits with or without autograd.
  const bool joint = kernels.joint_gate_conv() && !vector_cell && x_seq.defined() &&
                     (is_training() || channels_last);
  // Channels-last encoding with a 5×5 kernel: the gate convolution by
  // Winograd's F(4×4, 5×5), with the weight's Winograd transforms cached
  // (the whole weight, and its input half for the first step); the weights
  // themselves are then needed only as they are, for a backward pass.
  const bool winograd = joint && channels_last && kernels.winograd() && winograd_kernel_size(kernel);
  torch::Tensor u_joint, u_x;
  if (winograd) std::tie(u_joint, u_x) = winograd_weights();
  torch::Tensor wx = in_channels > 0 ? weight.narrow(1, 0, in_channels) : torch::Tensor();
  torch::Tensor wh = weight.narrow(1, in_channels, out_channels);
  torch::Tensor w_joint = joint && !winograd ? weight.contiguous(format) : torch::Tensor();
  if (vector_cell) {
    if (wx.defined()) wx = wx.reshape({4 * out_channels, in_channels});
    wh = wh.reshape({4 * out_channels, out_channels});
  } else if (!winograd) {
    if (wx.defined()) wx = wx.contiguous(format);
    if (!joint) wh = wh.contiguous(format);
  }
  // Per-step pieces come from split(), not narrow(): split's backward
  // gathers the T step gradients in one concatenation, whereas T narrows
  // would each scatter into a zero-filled gradient of the whole sequence.
  std::vector<torch::Tensor> xs, zxs;
  if (joint) {
    xs = x_seq.split(batch, 0);
  } else if (x_seq.defined()) {
    // Input half of the gate convolution for all steps at once (with the bias).
    torch::Tensor zx_all = vector_cell ? torch::linear(x_seq, wx, bias)
                                       : torch::conv2d(x_seq, wx, bias, 1, pad);
    zxs = zx_all.split(batch, 0);
  }
  torch::Tensor c = init.c, h = init.h;
  std::vector<torch::Tensor> hs;
  hs.reserve(steps);
  for (int64_t t = 0; t < steps; ++t) {
    torch::Tensor zx = zxs.empty() ? torch::Tensor() : zxs[t];
    torch::Tensor zh;
    if (joint) {
      // The zero state contributes nothing: the first step sees x alone.
      if (winograd) {
        zx = h.defined() ? conv2d_winograd(torch::cat({xs[t], h}, 1), weight, bias, u_joint)
                         : conv2d_winograd(xs[t], wx, bias, u_x);
      } else {
        zx = h.defined() ? torch::conv2d(torch::cat({xs[t], h}, 1), w_joint, bias, 1, pad)
                         : torch::conv2d(xs[t], wx, bias, 1, pad);
      }
    } else if (h.defined()) {
      // The bias goes with zh only when there is no input half to carry it.
      const torch::Tensor& b = zx.defined() ? torch::Tensor() : bias;
      zh = vector_cell ? torch::linear(h, wh, b) : torch::conv2d(h, wh, b, 1, pad);
    } else if (!zx.defined()) {
      // No input and zero state: z is the bias alone.
      std::vector<int64_t> shape = {batch, 4 * out_channels};
      for (int64_t s : spatial) shape.push_back(s);
      std::vector<int64_t> bshape(shape.size(), 1);
      bshape[1] = 4 * out_channels;
      zh = bias.view(bshape).expand(shape);
    }
    auto [cn, hn] = kernels.fused_lstm() ? lstm_gates(zx, zh, c, 1.0) : lstm_gates_reference(zx, zh, c, 1.0);
    c = cn;
    h = hn;
    hs.push_back(h);
  }
  return {torch::cat(hs, 0), {c, h}};
}

std::pair<torch::Tensor, torch::Tensor> ConvLSTMCellImpl::winograd_weights() {
  std::lock_guard<std::mutex> lock(*winograd_mutex_);
  WinogradWeights& w = winograd_;
  if (!w.source.defined() || !w.source.is_same(weight) || w.data != weight.data_ptr() ||
      w.version != weight._version()) {
    w.source = weight;
    w.joint = winograd_weight(weight);
    w.input = winograd_weight(weight.narrow(1, 0, in_channels));
    w.data = weight.data_ptr();
    w.version = weight._version();
  }
  return {w.joint, w.input};
}

// -------------------------------------------------------------------- helpers

namespace {

torch::Tensor maybe_dropout(const torch::Tensor& x, double p, bool training) {
  if (!training || p <= 0.0) return x;
  return episodic::dropout(x, p);  // fused_ops.h: the mask drawn in parallel
}

std::vector<int64_t> checked_stages(const ModelOptions& o) {
  validate_options(o);
  return o.stage_kernels();
}

}  // namespace

// -------------------------------------------------------------------- Encoder

EncoderImpl::EncoderImpl(const ModelOptions& o)
    : stages_(static_cast<int64_t>(o.stage_channels().size())),
      dropout_(o.encoder_dropout()),
      coarse_grid_(o.coarse_grid()),
      colour_units_(o.colour_units()),
      colour_weight_(o.colour_weight()),
      kernel_sizes_(checked_stages(o)) {
  if (o.encoder_input() == "diff") motion_offset_ = o.channels();
  const auto& ch = o.stage_channels();
  for (int64_t s = 0; s < stages_; ++s) {
    // Conv block into stage s: stage 0 maps C → c0 with k0; later blocks keep
    // the previous stage's channels and kernel (the paper's table).
    const int64_t in = s == 0 ? o.encoder_channels() : ch[s - 1];
    const int64_t out = s == 0 ? ch[0] : ch[s - 1];
    const int64_t k = kernel_sizes_[s == 0 ? 0 : s - 1];
    auto conv = register_module("down" + std::to_string(s),
                                ConvParams(std::vector<int64_t>{out, in, k, k}, false, 0));
    init_truncated_normal(conv->weight, in * k * k, out * k * k);
    down_.push_back(conv);
    down_norm_.push_back(
        register_module("down" + std::to_string(s) + "_norm", LayerNorm2d(out, o.layer_norm_eps())));
    lstm_.push_back(register_module("lstm" + std::to_string(s), ConvLSTMCell(out, ch[s], kernel_sizes_[s])));
    lstm_norm_.push_back(
        register_module("lstm" + std::to_string(s) + "_norm", LayerNorm2d(ch[s], o.layer_norm_eps())));
  }
  const int64_t top = o.image_size() >> stages_;
  const int64_t ctop = ch.back();
  fc_ = register_module("fc",
                        ConvParams(std::vector<int64_t>{o.fc_units(), ctop, top, top}, true, o.fc_units()));
  init_truncated_normal(fc_->weight, ctop * top * top, o.fc_units());
  fc_lstm_ = register_module("fc_lstm", ConvLSTMCell(o.fc_units(), o.fc_units(), 1));
  if (coarse_grid_ > 0) {
    const int64_t cells = o.coarse_channels() * coarse_grid_ * coarse_grid_;
    const int64_t to = colour_units_ > 0 ? colour_units_ : o.fc_units();
    coarse_ = register_module("coarse", torch::nn::Linear(cells, to));
    init_truncated_normal(coarse_->weight, cells, to);
    torch::NoGradGuard ng;
    coarse_->bias.zero_();
  }
  if (colour_units_ > 0)
    colour_lstm_ = register_module("colour_lstm", ConvLSTMCell(colour_units_, colour_units_, 1));
}

void EncoderImpl::set_kernels(const KernelOptions& k) {
  kernels_ = k;
  for (auto& l : lstm_) l->kernels = k;
  fc_lstm_->kernels = k;
  if (colour_lstm_) colour_lstm_->kernels = k;
  for (auto& n : down_norm_) n->fused = k.fused_layer_norm();
  for (auto& n : lstm_norm_) n->fused = k.fused_layer_norm();
}

bool EncoderImpl::channels_last_encoding() const {
  return kernels_.channels_last() && kernels_.fused_lstm() && kernels_.fused_layer_norm() &&
         down_[0]->weight.size(0) >= kChannelsLastMinChannels;
}

torch::Tensor EncoderImpl::forward(const torch::Tensor& frames) {
  EPISODIC_CHECK(frames.dim() == 5, "encoder input must be [B, T, C, H, W], got " << frames.sizes());
  const int64_t b = frames.size(0), t = frames.size(1);
  torch::Tensor x = frames.transpose(0, 1).reshape({t * b, frames.size(2), frames.size(3), frames.size(4)});
  torch::Tensor seen = x;  // what the colour path averages
  if (motion_offset_ > 0) {
    seen = x.narrow(1, 0, motion_offset_);
    x = x.narrow(1, motion_offset_, x.size(1) - motion_offset_);
  }
  // The frames' g×g cell means, mapped: added to the fc output (to_fc), or
  // the colour LSTM's input, whose w·[c ; h] ends the latent (colour).
  torch::Tensor to_fc, colour;
  if (coarse_) {
    torch::Tensor cells = coarse_->forward(
        torch::adaptive_avg_pool2d(seen, {coarse_grid_, coarse_grid_}).reshape({t * b, -1}));
    if (colour_lstm_) {
      LstmState cs = colour_lstm_->run(torch::relu(cells), t, b, {}).last;
      colour = torch::cat({cs.c, cs.h}, 1);
      if (colour_weight_ != 1.0) colour = colour * colour_weight_;
    } else {
      to_fc = cells;
    }
  }
  // Encoding on CPU: the stack in channels-last memory (KernelOptions).
  const bool channels_last = channels_last_encoding() && x.is_cpu() && x.scalar_type() == torch::kFloat;
  const auto format = channels_last ? torch::MemoryFormat::ChannelsLast : torch::MemoryFormat::Contiguous;
  if (channels_last) x = x.contiguous(format);
  for (int64_t s = 0; s < stages_; ++s) {
    const int64_t k = down_[s]->weight.size(2);
    x = torch::conv2d(x, channels_last ? down_[s]->weight.contiguous(format) : down_[s]->weight, {}, 2,
                      k / 2);
    x = maybe_dropout(torch::relu(down_norm_[s]->forward(x)), dropout_, is_training());
    x = lstm_[s]->run(x, t, b, {}).h_seq;
    x = maybe_dropout(lstm_norm_[s]->forward(x), dropout_, is_training());
  }
  // fc: a valid conv over the whole top map = a matrix product.
  if (kernels_.fast_convolutions()) {
    x = torch::linear(x.reshape({t * b, -1}), fc_->weight.reshape({fc_->weight.size(0), -1}), fc_->bias);
  } else {
    x = torch::conv2d(x, fc_->weight, fc_->bias).reshape({t * b, -1});
  }
  if (to_fc.defined()) x = x + to_fc;
  x = maybe_dropout(torch::relu(x), dropout_, is_training());
  LstmState last = fc_lstm_->run(x, t, b, {}).last;
  if (colour.defined()) return torch::cat({last.c, last.h, colour}, 1);
  return torch::cat({last.c, last.h}, 1);
}

// -------------------------------------------------------------------- Decoder

DecoderImpl::DecoderImpl(const ModelOptions& o)
    : stages_(static_cast<int64_t>(o.stage_channels().size())),
      fc_units_(o.fc_units()),
      top_size_(o.image_size() >> o.stage_channels().size()),
      dropout_(o.decoder_dropout()),
      sigmoid_out_(o.output_activation() == "sigmoid"),
      frame_channels_(o.channels()),
      coarse_grid_(o.coarse_grid()),
      colour_units_(o.colour_units()),
      kernel_sizes_(checked_stages(o)) {
  const auto& ch = o.stage_channels();
  const int64_t ctop = ch.back();
  fc_lstm_ = register_module("fc_lstm", ConvLSTMCell(0, fc_units_, 1));
  fc_ = register_module("fc",
                        ConvParams(std::vector<int64_t>{fc_units_, ctop, top_size_, top_size_}, true, ctop));
  init_truncated_normal(fc_->weight, fc_units_, ctop * top_size_ * top_size_);
  lstm_.resize(stages_, nullptr);
  lstm_norm_.resize(stages_, nullptr);
  up_.resize(stages_, nullptr);
  up_norm_.resize(stages_, nullptr);
  for (int64_t s = stages_ - 1; s >= 0; --s) {
    const int64_t k = kernel_sizes_[s];
    int64_t in = ctop;
    if (s < stages_ - 1) {
      // Transposed conv block into stage s keeps the channels of stage s+1.
      in = ch[s + 1];
      up_[s] = register_module("up" + std::to_string(s),
                               ConvParams(std::vector<int64_t>{in, in, k, k}, false, 0));
      init_truncated_normal(up_[s]->weight, in * k * k, in * k * k);
      up_norm_[s] = register_module("up" + std::to_string(s) + "_norm", LayerNorm2d(in, o.layer_norm_eps()));
    }
    lstm_[s] = register_module("lstm" + std::to_string(s), ConvLSTMCell(in, ch[s], k));
    lstm_norm_[s] = register_module("lstm" + std::to_string(s) + "_norm",
                                    LayerNorm2d(ch[s], o.layer_norm_eps()));
  }
  const int64_t k0 = kernel_sizes_[0];
  const int64_t cout = o.decoder_channels();
  out_ = register_module("out", ConvParams(std::vector<int64_t>{ch[0], cout, k0, k0}, true, cout));
  init_truncated_normal(out_->weight, ch[0] * k0 * k0, cout * k0 * k0);
  if (coarse_grid_ > 0) {
    const int64_t cells = cout * coarse_grid_ * coarse_grid_;
    const int64_t from = colour_units_ > 0 ? colour_units_ : fc_units_;
    coarse_ = register_module("coarse", torch::nn::Linear(from, cells));
    init_truncated_normal(coarse_->weight, from, cells);
    torch::NoGradGuard ng;
    coarse_->bias.zero_();
  }
  if (colour_units_ > 0) colour_lstm_ = register_module("colour_lstm", ConvLSTMCell(0, colour_units_, 1));
  if (o.decoder_reads_context()) {
    namespace nn = torch::nn;
    const int64_t c = o.channels(), kc = o.context_channels();
    content_in_ = register_module("content_in", nn::Conv2d(nn::Conv2dOptions(c, kc, 3).padding(1)));
    content_mid_ = register_module("content_mid", nn::Conv2d(nn::Conv2dOptions(kc, kc, 3).padding(1)));
    head_hidden_ = register_module("head_hidden", nn::Conv2d(nn::Conv2dOptions(cout + kc, kc, 3).padding(1)));
    head_out_ = register_module("head_out", nn::Conv2d(nn::Conv2dOptions(kc, c, 1)));
    // Zero residual at the start: the untrained decoder copies the last frame.
    torch::NoGradGuard ng;
    head_out_->weight.zero_();
    head_out_->bias.zero_();
  }
}

void DecoderImpl::set_kernels(const KernelOptions& k) {
  kernels_ = k;
  fc_lstm_->kernels = k;
  if (colour_lstm_) colour_lstm_->kernels = k;
  for (auto& l : lstm_) l->kernels = k;
  for (auto& n : lstm_norm_) n->fused = k.fused_layer_norm();
  for (auto& n : up_norm_)
    if (n) n->fused = k.fused_layer_norm();
}

torch::Tensor DecoderImpl::forward(const torch::Tensor& latent, int64_t steps, const torch::Tensor& context) {
  const int64_t n = colour_units_;
  EPISODIC_CHECK(latent.dim() == 2 && latent.size(1) == 2 * fc_units_ + 2 * n,
                 "decoder input must be [B, " << 2 * fc_units_ + 2 * n << "], got " << latent.sizes());
  const int64_t b = latent.size(0);
  if (head_out_) {
    EPISODIC_CHECK(
        context.defined() && context.dim() == 4 && context.size(0) == b && context.size(1) == frame_channels_,
        "this decoder reads the last observed frame ["
            << b << ", " << frame_channels_ << ", H, W] beside V, got "
            << (context.defined() ? context.sizes() : torch::IntArrayRef{}));
  } else {
    EPISODIC_CHECK(!context.defined(), "this decoder reads V alone; it was given a context frame");
  }
  LstmState v{latent.narrow(1, 0, fc_units_), latent.narrow(1, fc_units_, fc_units_)};
  torch::Tensor x = fc_lstm_->run({}, steps, b, v).h_seq;  // [T·B, F]
  x = maybe_dropout(x, dropout_, is_training());
  torch::Tensor coarse;  // [T·B, C_out, g, g], from the colour LSTM's output or else the top LSTM's
  if (coarse_) {
    torch::Tensor from = x;
    if (colour_lstm_) {
      LstmState cv{latent.narrow(1, 2 * fc_units_, n), latent.narrow(1, 2 * fc_units_ + n, n)};
      from = colour_lstm_->run({}, steps, b, cv).h_seq;  // [T·B, n]
    }
    coarse = coarse_->forward(from).view({steps * b, out_->weight.size(1), coarse_grid_, coarse_grid_});
  }
  const int64_t ctop = fc_->weight.size(1);
  // fc: transposed conv of a 1×1 map to the top map = a matrix product.
  if (kernels_.fast_convolutions()) {
    x = torch::matmul(x, fc_->weight.reshape({fc_units_, -1})).view({steps * b, ctop, top_size_, top_size_}) +
        fc_->bias.view({1, ctop, 1, 1});
  } else {
    x = torch::conv_transpose2d(x.view({steps * b, fc_units_, 1, 1}), fc_->weight, fc_->bias);
  }
  x = maybe_dropout(torch::relu(x), dropout_, is_training());
  auto up = [&](const torch::Tensor& in, const torch::Tensor& w, const torch::Tensor& bias) {
    const int64_t k = w.size(2);
    if (kernels_.fast_convolutions()) return conv_transpose2d_stride2(in, w, bias);
    return torch::conv_transpose2d(in, w, bias, 2, k / 2, 1);
  };
  for (int64_t s = stages_ - 1; s >= 0; --s) {
    if (s < stages_ - 1) {
      x = up(x, up_[s]->weight, {});
      x = maybe_dropout(torch::relu(up_norm_[s]->forward(x)), dropout_, is_training());
    }
    x = lstm_[s]->run(x, steps, b, {}).h_seq;
    x = maybe_dropout(lstm_norm_[s]->forward(x), dropout_, is_training());
  }
  x = up(x, out_->weight, out_->bias);
  if (coarse.defined())
    x = x + torch::nn::functional::interpolate(coarse, torch::nn::functional::InterpolateFuncOptions()
                                                           .size(std::vector<int64_t>{x.size(2), x.size(3)})
                                                           .mode(torch::kBilinear)
                                                           .align_corners(false));
  if (head_out_) {
    // Content features of the last frame, the same for every step: [B, K, H, W]
    // joined with each step's map [T·B, C_out, H, W] (time-major, as x).
    const torch::Tensor ctx = context.to(x.dtype()).contiguous();
    torch::Tensor f = torch::relu(content_mid_->forward(torch::relu(content_in_->forward(ctx))));
    f = f.unsqueeze(0)
            .expand({steps, b, f.size(1), f.size(2), f.size(3)})
            .reshape({steps * b, f.size(1), f.size(2), f.size(3)});
    torch::Tensor r = head_out_->forward(torch::relu(head_hidden_->forward(torch::cat({x, f}, 1))));
    x = r + ctx.unsqueeze(0).expand({steps, b, ctx.size(1), ctx.size(2), ctx.size(3)}).reshape(r.sizes());
    return x.view({steps, b, x.size(1), x.size(2), x.size(3)}).transpose(0, 1).contiguous();
  }
  auto activate = [&](const torch::Tensor& y) { return sigmoid_out_ ? torch::sigmoid(y) : torch::relu(y); };
  // Channels beyond the frame's (decoder_output "frames+diff") are linear.
  x = x.size(1) == frame_channels_ ? activate(x)
                                   : torch::cat({activate(x.narrow(1, 0, frame_channels_)),
                                                 x.narrow(1, frame_channels_, x.size(1) - frame_channels_)},
                                                1);
  return x.view({steps, b, x.size(1), x.size(2), x.size(3)}).transpose(0, 1).contiguous();
}

}  // namespace episodic

#include "model/composite_model.h"

#include <cmath>
#include <cstring>
#include <map>
#include <sstream>

#include "model/checkpoint.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace {

// Presets are data: only the hyper-parameters differ, never the code.
std::map<std::string, ModelOptions> make_presets() {
  std::map<std::string, ModelOptions> p;
  // The paper network (defaults of ModelOptions): 128×128×3, 5 stages, fc 1000.
  p["paper-128"] = ModelOptions();
  // Main CPU preset: 64×64, 4 stages, narrower channels and fc.
  p["cpu-64"] = ModelOptions()
                    .name("cpu-64")
                    .image_size(64)
                    .stage_channels({16, 16, 32, 32})
                    .stage_kernels({5, 5, 3, 3})
                    .fc_units(256);
  // A mid-size network for tests of the full kernel mix (5×5 and 3×3).
  p["small-32"] = ModelOptions()
                      .name("small-32")
                      .image_size(32)
                      .stage_channels({8, 8, 16})
                      .stage_kernels({5, 3, 3})
                      .fc_units(64);
  // A few thousand parameters: unit tests.
  p["tiny"] = ModelOptions()
                  .name("tiny")
                  .image_size(16)
                  .stage_channels({3, 4})
                  .stage_kernels({3, 3})
                  .fc_units(6);
  return p;
}

const std::map<std::string, ModelOptions>& presets() {
  static const std::map<std::string, ModelOptions> p = make_presets();
  return p;
}

}  // namespace

ModelOptions preset(const std::string& name) {
  auto it = presets().find(name);
  if (it == presets().end()) {
    std::string known;
    for (const auto& n : preset_names()) known += (known.empty() ? "" : ", ") + n;
    throw Error("unknown model preset '" + name + "' (known: " + known + ")");
  }
  return it->second;
}

std::vector<std::string> preset_names() {
  return {"paper-128", "cpu-64", "small-32", "tiny"};
}

void validate_options(const ModelOptions& o) {
  auto fail = [&](const std::string& what) {
    throw Error("model options '" + o.name() + "': " + what);
  };
  if (o.channels() < 1) fail("channels must be >= 1, got " + std::to_string(o.channels()));
  if (o.frames_in() < 1 || o.frames_out() < 1)
    fail("frames_in and frames_out must be >= 1, got " + std::to_string(o.frames_in()) + " and " +
         std::to_string(o.frames_out()));
  const auto& ch = o.stage_channels();
  const auto& ks = o.stage_kernels();
  if (ch.empty()) fail("stage_channels must name at least one stage");
  if (ks.size() != ch.size())
    fail("stage_kernels has " + std::to_string(ks.size()) + " entries, stage_channels " +
         std::to_string(ch.size()) + " (one kernel per stage expected)");
  for (size_t s = 0; s < ch.size(); ++s) {
    if (ch[s] < 1) fail("stage_channels[" + std::to_string(s) + "] must be >= 1");
    if (ks[s] < 1 || ks[s] % 2 == 0)
      fail("stage_kernels[" + std::to_string(s) + "] must be odd and >= 1, got " +
           std::to_string(ks[s]));
  }
  const int64_t div = int64_t{1} << ch.size();
  if (o.image_size() < div || o.image_size() % div != 0)
    fail("image_size " + std::to_string(o.image_size()) + " must be a multiple of 2^stages = " +
         std::to_string(div));
  if (o.fc_units() < 1) fail("fc_units must be >= 1");
  for (double p : {o.encoder_dropout(), o.decoder_dropout()})
    if (!(p >= 0.0 && p < 1.0)) fail("dropout must be in [0, 1), got " + std::to_string(p));
  if (!(o.latent_noise() >= 0.0)) fail("latent_noise must be >= 0");
  if (!(o.layer_norm_eps() > 0.0)) fail("layer_norm_eps must be > 0");
  if (o.output_activation() != "sigmoid" && o.output_activation() != "relu")
    fail("output_activation must be 'sigmoid' or 'relu', got '" + o.output_activation() + "'");
  if (o.decoder_input_norm() != "none" && o.decoder_input_norm() != "batch")
    fail("decoder_input_norm must be 'none' or 'batch', got '" + o.decoder_input_norm() + "'");
  if (o.input_norm() != "none" && o.input_norm() != "frame")
    fail("input_norm must be 'none' or 'frame', got '" + o.input_norm() + "'");
  if (o.encoder_input() != "frames" && o.encoder_input() != "frames+diff")
    fail("encoder_input must be 'frames' or 'frames+diff', got '" + o.encoder_input() + "'");
  if (o.decoder_output() != "frames" && o.decoder_output() != "frames+diff")
    fail("decoder_output must be 'frames' or 'frames+diff', got '" + o.decoder_output() + "'");
  if (!(o.diff_scale() > 0.0) || !std::isfinite(o.diff_scale()))
    fail("diff_scale must be a positive number, got " + std::to_string(o.diff_scale()));
  if (o.coarse_grid() < 0 || (o.coarse_grid() > 0 && o.image_size() % o.coarse_grid() != 0))
    fail("coarse_grid must be 0 (none) or a positive divisor of image_size " + std::to_string(o.image_size()) +
         ", got " + std::to_string(o.coarse_grid()));
  if (o.colour_units() < 0) fail("colour_units must be >= 0, got " + std::to_string(o.colour_units()));
  if (o.colour_units() > 0 && o.coarse_grid() == 0)
    fail("colour_units " + std::to_string(o.colour_units()) + " needs the coarse colour path (coarse_grid > 0)");
  if (!(o.colour_weight() > 0.0) || !std::isfinite(o.colour_weight()))
    fail("colour_weight must be a positive number, got " + std::to_string(o.colour_weight()));
}

CompositeModelImpl::CompositeModelImpl(const ModelOptions& options) : options_(options) {
  validate_options(options_);
  encoder = register_module("encoder", Encoder(options_));
  decoder_recon = register_module("decoder_recon", Decoder(options_));
  decoder_pred = register_module("decoder_pred", Decoder(options_));
  if (options_.decoder_input_norm() == "batch")
    latent_norm = register_module(
        "latent_norm", torch::nn::BatchNorm1d(torch::nn::BatchNorm1dOptions(options_.latent_dim())
                                                   .affine(false)
                                                   .momentum(0.05)
                                                   .eps(1e-5)));
  set_kernels(kernels_);
}

void CompositeModelImpl::set_kernels(const KernelOptions& k) {
  kernels_ = k;
  encoder->set_kernels(k);
  decoder_recon->set_kernels(k);
  decoder_pred->set_kernels(k);
}

namespace {
void check_frames(const torch::Tensor& f, const ModelOptions& o, int64_t t, const char* what) {
  EPISODIC_CHECK(f.dim() == 5 && f.size(1) == t && f.size(2) == o.channels() &&
                     f.size(3) == o.image_size() && f.size(4) == o.image_size(),
                 what << " must be [B, " << t << ", " << o.channels() << ", " << o.image_size()
                      << ", " << o.image_size() << "] for model '" << o.name() << "', got "
                      << f.sizes());
}
}  // namespace

torch::Tensor CompositeModelImpl::encode(const torch::Tensor& frames) {
  check_frames(frames, options_, options_.frames_in(), "encoder input");
  const torch::Tensor x = options_.input_norm() == "frame" ? standardise_frames(frames) : frames;
  if (options_.encoder_input() == "frames+diff")
    return encoder->forward(torch::cat({x, temporal_differences(x, {}, options_.diff_scale())}, 2));
  return encoder->forward(x);
}

torch::Tensor CompositeModelImpl::decoder_input(const torch::Tensor& latent) {
  EPISODIC_CHECK(latent.dim() == 2 && latent.size(1) == options_.latent_dim(),
                 "latent must be [B, " << options_.latent_dim() << "] for model '" << options_.name() << "', got "
                                       << latent.sizes());
  if (!latent_norm) {
    const int64_t n = options_.colour_units();
    if (n == 0 || options_.colour_weight() == 1.0) return latent;
    // The decoders read the colour state itself, not its matching weight.
    const int64_t m = 2 * options_.fc_units();
    return torch::cat({latent.narrow(1, 0, m), latent.narrow(1, m, 2 * n) / options_.colour_weight()}, 1);
  }
  if (is_training() && latent.size(0) < 2)
    throw Error("model '" + options_.name() +
                "': decoder_input_norm 'batch' needs at least 2 clips per training batch");
  return latent_norm->forward(latent);
}

void CompositeModelImpl::set_latent_statistics(const torch::Tensor& mean, const torch::Tensor& var) {
  if (!latent_norm) return;
  const int64_t d = options_.latent_dim();
  EPISODIC_CHECK(mean.numel() == d && var.numel() == d,
                 "latent statistics must have " << d << " values, got " << mean.numel() << " and " << var.numel());
  torch::NoGradGuard no_grad;
  auto& rm = latent_norm->running_mean;
  auto& rv = latent_norm->running_var;
  rm.copy_(mean.reshape({d}).to(rm.device(), rm.scalar_type()));
  rv.copy_(var.reshape({d}).to(rv.device(), rv.scalar_type()));
}

torch::Tensor CompositeModelImpl::frames_of(const torch::Tensor& decoded) const {
  return decoded.size(2) == options_.channels() ? decoded : decoded.narrow(2, 0, options_.channels());
}

torch::Tensor CompositeModelImpl::decode_reconstruction(const torch::Tensor& latent) {
  return frames_of(decoder_recon->forward(decoder_input(latent), options_.frames_in()));
}

torch::Tensor CompositeModelImpl::decode_prediction(const torch::Tensor& latent) {
  return frames_of(decoder_pred->forward(decoder_input(latent), options_.frames_out()));
}

ModelOutput CompositeModelImpl::forward(const torch::Tensor& frames_in) {
  ModelOutput out;
  out.latent = encode(frames_in);
  torch::Tensor v = decoder_input(out.latent);
  if (is_training() && options_.latent_noise() > 0.0) {
    v = v + torch::randn_like(v) * options_.latent_noise();
  }
  torch::Tensor recon = decoder_recon->forward(v, options_.frames_in());
  torch::Tensor pred = decoder_pred->forward(v, options_.frames_out());
  out.recon = frames_of(recon);
  out.pred = frames_of(pred);
  if (options_.decoder_output() == "frames+diff") {
    const int64_t c = options_.channels();
    out.recon_diff = recon.narrow(2, c, c);
    out.pred_diff = pred.narrow(2, c, c);
    out.diff_scale = options_.diff_scale();
  }
  return out;
}

torch::Tensor temporal_differences(const torch::Tensor& frames, const torch::Tensor& previous, double scale) {
  EPISODIC_CHECK(frames.dim() == 5, "frames must be [B, T, C, H, W], got " << frames.sizes());
  const int64_t t = frames.size(1);
  torch::Tensor first = previous.defined() ? frames.narrow(1, 0, 1) - previous.unsqueeze(1)
                                           : torch::zeros_like(frames.narrow(1, 0, 1));
  torch::Tensor d = t > 1 ? torch::cat({first, frames.narrow(1, 1, t - 1) - frames.narrow(1, 0, t - 1)}, 1) : first;
  return scale == 1.0 ? d : d * scale;
}

torch::Tensor standardise_frames(const torch::Tensor& frames) {
  EPISODIC_CHECK(frames.dim() == 5, "frames must be [B, T, C, H, W], got " << frames.sizes());
  const torch::Tensor mu = frames.mean({3, 4}, /*keepdim=*/true);                            // [B,T,C,1,1]
  const torch::Tensor sd = (frames - mu).pow(2).mean({3, 4}, true).add(1e-6).sqrt();        // [B,T,C,1,1]
  return (frames - mu) / sd * sd.mean(1, true) + mu.mean(1, true);
}

// ----------------------------------------------------------------------- loss

namespace {

// Per-frame loss [T] of y against x (both [B, T, C, H, W]); w optional weights.
torch::Tensor frame_losses(const torch::Tensor& y, const torch::Tensor& x, const torch::Tensor& w,
                           const LossOptions& opt) {
  const std::vector<int64_t> dims = {0, 2, 3, 4};
  auto weighted = [&](torch::Tensor e, int64_t dv, int64_t dh) {
    if (!w.defined()) return e;
    torch::Tensor wc = w;
    if (dv && wc.size(3) > 1) wc = wc.narrow(3, 1, wc.size(3) - 1);
    if (dh && wc.size(4) > 1) wc = wc.narrow(4, 1, wc.size(4) - 1);
    return e * wc;
  };
  torch::Tensor mse = weighted((x - y).pow(2), 0, 0).mean(dims);
  const int64_t h = x.size(3), wd = x.size(4);
  auto gdl_term = [&](const torch::Tensor& gx, const torch::Tensor& gy, int64_t dv, int64_t dh) {
    torch::Tensor d = gx.abs() - gy.abs();
    torch::Tensor e = opt.gdl_alpha() == 2.0 ? d.pow(2) : d.abs().pow(opt.gdl_alpha());
    return weighted(e, dv, dh).mean(dims);
  };
  torch::Tensor gdl = torch::zeros_like(mse);
  if (h > 1) {
    torch::Tensor dxv = x.narrow(3, 1, h - 1) - x.narrow(3, 0, h - 1);
    torch::Tensor dyv = y.narrow(3, 1, h - 1) - y.narrow(3, 0, h - 1);
    gdl = gdl + gdl_term(dxv, dyv, 1, 0);
  }
  if (wd > 1) {
    torch::Tensor dxh = x.narrow(4, 1, wd - 1) - x.narrow(4, 0, wd - 1);
    torch::Tensor dyh = y.narrow(4, 1, wd - 1) - y.narrow(4, 0, wd - 1);
    gdl = gdl + gdl_term(dxh, dyh, 0, 1);
  }
  return (1.0 - opt.eta()) * mse + opt.eta() * 0.5 * gdl;
}

}  // namespace

LossParts composite_loss(const ModelOutput& out, const torch::Tensor& target_in,
                         const torch::Tensor& target_future, const LossOptions& opt) {
  EPISODIC_CHECK(out.recon.sizes() == target_in.sizes(),
                 "reconstruction " << out.recon.sizes() << " vs target " << target_in.sizes());
  EPISODIC_CHECK(out.pred.sizes() == target_future.sizes(),
                 "prediction " << out.pred.sizes() << " vs target " << target_future.sizes());
  LossParts parts;
  auto reduce = [&](const torch::Tensor& l) { return opt.sum_frames() ? l.sum() : l.mean(); };
  parts.recon = reduce(frame_losses(out.recon, target_in, opt.weight_recon(), opt));
  parts.pred = reduce(frame_losses(out.pred, target_future, opt.weight_pred(), opt));
  EPISODIC_CHECK(out.recon_diff.defined() == out.pred_diff.defined(),
                 "model output has differences from one decoder only");
  if (out.recon_diff.defined()) {
    EPISODIC_CHECK(out.recon_diff.sizes() == target_in.sizes() && out.pred_diff.sizes() == target_future.sizes(),
                   "differences " << out.recon_diff.sizes() << " / " << out.pred_diff.sizes() << " vs targets "
                                  << target_in.sizes() << " / " << target_future.sizes());
    torch::Tensor din, dfu;
    {
      torch::NoGradGuard ng;
      din = temporal_differences(target_in, {}, out.diff_scale);
      dfu = temporal_differences(target_future, target_in.select(1, target_in.size(1) - 1), out.diff_scale);
    }
    parts.recon_diff = reduce(frame_losses(out.recon_diff, din, {}, opt));
    parts.pred_diff = reduce(frame_losses(out.pred_diff, dfu, {}, opt));
    parts.recon = parts.recon + opt.diff_weight() * parts.recon_diff;
    parts.pred = parts.pred + opt.diff_weight() * parts.pred_diff;
  }
  parts.total = parts.recon + parts.pred;
  return parts;
}

// ---------------------------------------------------------------- fingerprint

std::string model_fingerprint(const CompositeModel& model) {
  const std::string json = options_to_json(model->options());
  uint64_t h = fnv1a64(json.data(), json.size());
  torch::NoGradGuard ng;
  auto hash_named = [&](const torch::OrderedDict<std::string, torch::Tensor>& items) {
    for (const auto& item : items) {
      h = fnv1a64(item.key().data(), item.key().size(), h);
      torch::Tensor t = item.value().detach().to(torch::kCPU, torch::kFloat).contiguous();
      for (int64_t s : t.sizes()) h = fnv1a64(&s, sizeof(s), h);
      h = fnv1a64(t.data_ptr(), static_cast<size_t>(t.numel()) * sizeof(float), h);
    }
  };
  hash_named(model->named_parameters(true));
  hash_named(model->named_buffers(true));
  return hex64(h);
}

}  // namespace episodic

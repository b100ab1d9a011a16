#include "model/composite_model.h"

#include <cmath>
#include <cstring>
#include <sstream>

#include "model/checkpoint.h"
#include "model/fused_ops.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic {

CompositeModelImpl::CompositeModelImpl(const ModelOptions& options) : options_(options) {
  validate_options(options_);
  encoder = register_module("encoder", Encoder(options_));
  decoder_recon = register_module("decoder_recon", Decoder(options_));
  decoder_pred = register_module("decoder_pred", Decoder(options_));
  if (options_.decoder_input_norm() == "batch")
    latent_norm = register_module(
        "latent_norm",
        torch::nn::BatchNorm1d(
            torch::nn::BatchNorm1dOptions(options_.latent_dim()).affine(false).momentum(0.05).eps(1e-5)));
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
  EPISODIC_CHECK(f.dim() == 5 && f.size(1) == t && f.size(2) == o.channels() && f.size(3) == o.image_size() &&
                     f.size(4) == o.image_size(),
                 what << " must be [B, " << t << ", " << o.channels() << ", " << o.image_size() << ", "
                      << o.image_size() << "] for model '" << o.name() << "', got " << f.sizes());
}
}  // namespace

torch::Tensor CompositeModelImpl::encode(const torch::Tensor& frames) {
  check_frames(frames, options_, options_.frames_in(), "encoder input");
  const torch::Tensor x = options_.input_norm() == "frame" ? standardise_frames(frames) : frames;
  if (options_.encoder_input() != "frames")
    return encoder->forward(torch::cat({x, temporal_differences(x, {}, options_.diff_scale())}, 2));
  return encoder->forward(x);
}

torch::Tensor CompositeModelImpl::decoder_input(const torch::Tensor& latent) {
  EPISODIC_CHECK(latent.dim() == 2 && latent.size(1) == options_.latent_dim(),
                 "latent must be [B, " << options_.latent_dim() << "] for model '" << options_.name()
                                       << "', got " << latent.sizes());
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
  EPISODIC_CHECK(mean.numel() == d && var.numel() == d, "latent statistics must have "
                                                            << d << " values, got " << mean.numel() << " and "
                                                            << var.numel());
  torch::NoGradGuard no_grad;
  auto& rm = latent_norm->running_mean;
  auto& rv = latent_norm->running_var;
  rm.copy_(mean.reshape({d}).to(rm.device(), rm.scalar_type()));
  rv.copy_(var.reshape({d}).to(rv.device(), rv.scalar_type()));
}

torch::Tensor CompositeModelImpl::frames_of(const torch::Tensor& decoded) const {
  return decoded.size(2) == options_.channels() ? decoded : decoded.narrow(2, 0, options_.channels());
}

torch::Tensor CompositeModelImpl::decode_reconstruction(const torch::Tensor& latent,
                                                        const torch::Tensor& context) {
  return frames_of(decoder_recon->forward(decoder_input(latent), options_.frames_in(), context));
}

torch::Tensor CompositeModelImpl::decode_prediction(const torch::Tensor& latent,
                                                    const torch::Tensor& context) {
  return frames_of(decoder_pred->forward(decoder_input(latent), options_.frames_out(), context));
}

torch::Tensor CompositeModelImpl::context_frame(const torch::Tensor& frames_in) const {
  if (!options_.decoder_reads_context()) return {};
  check_frames(frames_in, options_, options_.frames_in(), "encoder input");
  return frames_in.select(1, options_.frames_in() - 1);
}

torch::Tensor CompositeModelImpl::with_latent_noise(const torch::Tensor& v) {
  if (!is_training() || options_.latent_noise() <= 0.0) return v;
  // On the CPU from model_generator(), so that parts of one batch on
  // several threads draw reproducibly (fused_ops.h).
  const torch::Tensor noise = v.is_cpu() ? at::randn(v.sizes(), model_generator(), v.options())
                                         : torch::randn_like(v);
  return v + noise * options_.latent_noise();
}

ModelOutput CompositeModelImpl::decode(const torch::Tensor& v, const torch::Tensor& context) {
  ModelOutput out;
  torch::Tensor recon = decoder_recon->forward(v, options_.frames_in(), context);
  torch::Tensor pred = decoder_pred->forward(v, options_.frames_out(), context);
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

ModelOutput CompositeModelImpl::forward(const torch::Tensor& frames_in) {
  const torch::Tensor latent = encode(frames_in);
  ModelOutput out = decode(with_latent_noise(decoder_input(latent)), context_frame(frames_in));
  out.latent = latent;
  return out;
}

torch::Tensor temporal_differences(const torch::Tensor& frames, const torch::Tensor& previous, double scale) {
  EPISODIC_CHECK(frames.dim() == 5, "frames must be [B, T, C, H, W], got " << frames.sizes());
  const int64_t t = frames.size(1);
  torch::Tensor first = previous.defined() ? frames.narrow(1, 0, 1) - previous.unsqueeze(1)
                                           : torch::zeros_like(frames.narrow(1, 0, 1));
  torch::Tensor d = t > 1 ? torch::cat({first, frames.narrow(1, 1, t - 1) - frames.narrow(1, 0, t - 1)}, 1)
                          : first;
  return scale == 1.0 ? d : d * scale;
}

torch::Tensor standardise_frames(const torch::Tensor& frames) {
  EPISODIC_CHECK(frames.dim() == 5, "frames must be [B, T, C, H, W], got " << frames.sizes());
  const torch::Tensor mu = frames.mean({3, 4}, /*keepdim=*/true);                     // [B,T,C,1,1]
  const torch::Tensor sd = (frames - mu).pow(2).mean({3, 4}, true).add(1e-6).sqrt();  // [B,T,C,1,1]
  return (frames - mu) / sd * sd.mean(1, true) + mu.mean(1, true);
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

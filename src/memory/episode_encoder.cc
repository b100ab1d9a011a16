#include "memory/episode_encoder.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

#include "model/checkpoint.h"
#include "model/clip_tensor.h"
#include "util/error.h"
#include "util/psnr.h"

namespace episodic {

std::vector<double> psnr_per_frame(const torch::Tensor& output, const torch::Tensor& truth) {
  EPISODIC_CHECK(output.sizes() == truth.sizes(),
                 "PSNR of " << output.sizes() << " against " << truth.sizes());
  const torch::Tensor o = output.to(torch::kCPU, torch::kFloat).contiguous();
  const torch::Tensor t = truth.to(torch::kCPU, torch::kFloat).contiguous();
  const int64_t frames = o.size(0), n = o.numel() / std::max<int64_t>(1, frames);
  std::vector<double> out;
  for (int64_t f = 0; f < frames; ++f)
    out.push_back(psnr(o.data_ptr<float>() + f * n, t.data_ptr<float>() + f * n, static_cast<size_t>(n)));
  return out;
}

namespace {
std::atomic<int64_t> g_loads{0};
}  // namespace

int64_t EpisodeEncoder::loads() { return g_loads.load(); }

EpisodeEncoder EpisodeEncoder::load(const std::filesystem::path& checkpoint, const torch::Device& device) {
  Checkpoint c = load_checkpoint(checkpoint, device);
  ++g_loads;
  std::error_code ec;
  auto abs = std::filesystem::absolute(checkpoint, ec);
  return EpisodeEncoder(c.model, ec ? checkpoint : abs, device);
}

EpisodeEncoder::EpisodeEncoder(CompositeModel model, std::filesystem::path checkpoint,
                               const torch::Device& device)
    : model_(std::move(model)), checkpoint_(std::move(checkpoint)), device_(device) {
  model_->to(device_);
  model_->eval();
  fingerprint_ = model_fingerprint(model_);
}

SampleOptions EpisodeEncoder::sample_options(bool center_crop) const {
  SampleOptions s;
  s.frames = static_cast<int>(options().frames_in() + options().frames_out());
  s.height = s.width = static_cast<int>(options().image_size());
  s.center_crop = center_crop;
  return s;
}

MemoryHeader EpisodeEncoder::memory_header() const {
  MemoryHeader h;
  h.latent_dim = latent_dim();
  h.model_fingerprint = fingerprint_;
  h.model_checkpoint = checkpoint_.string();
  h.model_name = options().name();
  h.model_options_json = options_to_json(options());
  h.frames_in = static_cast<int>(options().frames_in());
  h.frames_out = static_cast<int>(options().frames_out());
  h.image_size = static_cast<int>(options().image_size());
  return h;
}

std::vector<std::vector<float>> EpisodeEncoder::encode(const std::vector<Clip>& clips) {
  if (clips.empty()) return {};
  const int fin = static_cast<int>(options().frames_in());
  const int size = static_cast<int>(options().image_size());
  std::vector<torch::Tensor> frames;
  for (const Clip& c : clips) {
    if (c.frames < fin || c.height != size || c.width != size)
      throw Error("clip of " + std::to_string(c.frames) + " frames of " + std::to_string(c.width) + "x" +
                  std::to_string(c.height) + " does not fit model '" + options().name() + "', which reads " +
                  std::to_string(fin) + " frames of " + std::to_string(size) + "x" + std::to_string(size));
    frames.push_back(clip_to_tensor(c, 0, fin));
  }
  torch::NoGradGuard no_grad;
  auto latent =
      model_->encode(torch::stack(frames).to(device_)).to(torch::kCPU, torch::kFloat32).contiguous();
  const int64_t d = latent.size(1);
  EPISODIC_CHECK(d == latent_dim(), "encoder gave " << d << "-d latents, expected " << latent_dim());
  std::vector<std::vector<float>> out;
  const float* p = latent.data_ptr<float>();
  for (size_t i = 0; i < clips.size(); ++i) out.emplace_back(p + i * d, p + (i + 1) * d);
  return out;
}

std::vector<float> EpisodeEncoder::encode(const Clip& clip) {
  return encode(std::vector<Clip>{clip}).front();
}

namespace {
torch::Tensor latent_tensor(const std::vector<float>& latent, int64_t dim, const torch::Device& dev) {
  if (static_cast<int64_t>(latent.size()) != dim)
    throw Error("latent has " + std::to_string(latent.size()) + " values, the model expects " +
                std::to_string(dim));
  return torch::from_blob(const_cast<float*>(latent.data()), {1, dim}, torch::kFloat32).clone().to(dev);
}
}  // namespace

torch::Tensor EpisodeEncoder::context_of(const Clip* input) const {
  if (!reads_context()) return {};
  const int64_t fin = options().frames_in(), size = options().image_size();
  if (!input)
    throw Error(
        "model '" + checkpoint_.string() +
        "' decodes from the latent and the episode's last observed frame; the episode's clip is needed");
  if (input->frames < fin || input->height != size || input->width != size)
    throw Error("the clip to decode from has " + std::to_string(input->frames) + " frames of " +
                std::to_string(input->width) + "x" + std::to_string(input->height) + ", model '" +
                checkpoint_.string() + "' needs " + std::to_string(fin) + " of " + std::to_string(size) +
                "x" + std::to_string(size));
  return clip_to_tensor(*input, static_cast<int>(fin - 1), 1).to(device_);  // [1, C, H, W]
}

Clip EpisodeEncoder::reconstruct(const std::vector<float>& latent, torch::Tensor* as_float,
                                 const Clip* input) {
  torch::NoGradGuard no_grad;
  auto f = model_->decode_reconstruction(latent_tensor(latent, latent_dim(), device_), context_of(input))[0]
               .to(torch::kCPU);
  if (as_float) *as_float = f;
  return tensor_to_clip(f);
}

Clip EpisodeEncoder::predict(const std::vector<float>& latent, torch::Tensor* as_float, const Clip* input) {
  torch::NoGradGuard no_grad;
  auto f = model_->decode_prediction(latent_tensor(latent, latent_dim(), device_), context_of(input))[0].to(
      torch::kCPU);
  if (as_float) *as_float = f;
  return tensor_to_clip(f);
}

}  // namespace episodic

// episodic/memory/episode_encoder.h — a trained model as the memory's encoder.
//
// Usage:
//   episodic::EpisodeEncoder enc = episodic::EpisodeEncoder::load("run/ckpt.pt");
//   episodic::Clip clip = episodic::read_clip("wave.webm", enc.sample_options());
//   std::vector<float> v = enc.encode(clip);          // [latent_dim]
//   episodic::Clip recon = enc.reconstruct(v);        // [frames_in, H, W, 3]
//
// Sampling rule (the training rule, docs/memory-schema.md): a clip is sampled
// as frames_in + frames_out equally spaced frames at the model's image size;
// the encoder reads the first frames_in. A still image is repeated frames_in
// times. The model runs in eval() mode (deterministic) without gradients.
// Thread-safety: one EpisodeEncoder per thread.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <string>
#include <vector>

#include "memory/memory_store.h"
#include "model/composite_model.h"
#include "video/clip.h"

namespace episodic {

class EpisodeEncoder {
 public:
  /// Loads a checkpoint (Error naming the file when it cannot).
  static EpisodeEncoder load(const std::filesystem::path& checkpoint,
                             const torch::Device& device = torch::kCPU);
  /// Checkpoints load() has read in this process so far (tests count the
  /// model loads of a request with it).
  static int64_t loads();
  /// Wraps a model in memory (tests, programs that trained it themselves).
  EpisodeEncoder(CompositeModel model, std::filesystem::path checkpoint,
                 const torch::Device& device = torch::kCPU);

  const ModelOptions& options() const { return model_->options(); }
  const std::string& fingerprint() const { return fingerprint_; }
  const std::filesystem::path& checkpoint() const { return checkpoint_; }
  /// The model's latent_dim: 2 * fc_units (V = [c ; h]), plus 2 * colour_units.
  int64_t latent_dim() const { return options().latent_dim(); }
  CompositeModel& model() { return model_; }

  /// frames_in + frames_out frames at the model's size (the training rule).
  SampleOptions sample_options(bool center_crop = false) const;
  /// What a memory built with this model records.
  MemoryHeader memory_header() const;

  /// clips: each [T >= frames_in, H, W, 3] at the model's size (the first
  /// frames_in frames are encoded) → n latents [latent_dim], one batch.
  std::vector<std::vector<float>> encode(const std::vector<Clip>& clips);
  std::vector<float> encode(const Clip& clip);

  /// latent [latent_dim] → frames [frames_in, H, W, 3] / [frames_out, H, W, 3];
  /// `as_float` receives the decoder's float output [T, C, H, W] in [0,1].
  /// `input`: the clip the latent was encoded from ([T >= frames_in, H, W, 3]
  /// at the model's size); models whose decoders read the last observed frame
  /// (reads_context()) need it and throw Error without it; others ignore it.
  Clip reconstruct(const std::vector<float>& latent, torch::Tensor* as_float = nullptr,
                   const Clip* input = nullptr);
  Clip predict(const std::vector<float>& latent, torch::Tensor* as_float = nullptr,
               const Clip* input = nullptr);
  /// Whether decoding needs the clip's last observed frame besides the latent
  /// (ModelOptions::decoder_context).
  bool reads_context() const { return options().decoder_reads_context(); }

 private:
  /// The decoders' context frame [1, C, H, W] from `input`, or undefined.
  torch::Tensor context_of(const Clip* input) const;
  CompositeModel model_;
  std::filesystem::path checkpoint_;
  torch::Device device_;
  std::string fingerprint_;
};

/// Per-frame PSNR (util/psnr.h: output clipped to [0, 1], 10·log10(1/MSE)
/// over all channels), both [T, C, H, W]; +inf for identical frames.
std::vector<double> psnr_per_frame(const torch::Tensor& output, const torch::Tensor& truth);

}  // namespace episodic

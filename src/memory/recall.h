// episodic/memory/recall.h — recall episodes by clip or by still image.
//
// Usage (a robot program, the `act` command):
//   auto r = episodic::Recaller::open("robot.db");        // model from the memory
//   std::vector<episodic::Match> m = r.recall_still("scene.png", {});
//   std::vector<episodic::Match> v = r.recall_source("demo.webm", {});
//   m[0].id, m[0].label, m[0].score, m[0].source, m[0].key_frames
//
// Without a checkpoint, the one recorded in the memory is loaded. A given
// checkpoint (or a model in memory) must have the memory's fingerprint;
// otherwise Error says which model the memory was built with.
// Query sampling follows memory/episode_encoder.h (the training rule), so a
// clip recalls the same clip stored by memorize with similarity 1.
// Thread-safety: one Recaller per thread.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "memory/episode_encoder.h"
#include "memory/memory.h"

namespace episodic {

class Recaller {
 public:
  /// Opens the memory and its model (`checkpoint`, or the memory's own).
  static Recaller open(const std::filesystem::path& memory,
                       const std::optional<std::filesystem::path>& checkpoint = std::nullopt,
                       const torch::Device& device = torch::kCPU);
  /// With an encoder already loaded (checked against the memory).
  Recaller(Memory memory, EpisodeEncoder encoder);

  /// clip: [T >= frames_in, H, W, 3] at the model's size.
  std::vector<Match> recall(const Clip& clip, const RecallOptions& opt);
  /// A single still image, repeated to fill the encoder's input frames.
  std::vector<Match> recall_still(const std::filesystem::path& image, const RecallOptions& opt);
  /// A video file, a frame folder or an image; `query` (optional) receives
  /// the frames the encoder read.
  std::vector<Match> recall_source(const std::filesystem::path& source, const RecallOptions& opt,
                                   Clip* query = nullptr);
  /// The query frames for a source as recall_source reads them.
  Clip read_query(const std::filesystem::path& source);

  Memory& memory() { return memory_; }
  EpisodeEncoder& encoder() { return encoder_; }

 private:
  Memory memory_;
  EpisodeEncoder encoder_;
};

/// Throws Error unless `encoder` made the memory's latents (fingerprint and
/// latent size), naming the memory's model and the given one.
void check_model_matches(const MemoryStore& store, const EpisodeEncoder& encoder);

}  // namespace episodic

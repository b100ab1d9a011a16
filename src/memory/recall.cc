#include "memory/recall.h"

#include "util/error.h"

namespace episodic {

void check_model_matches(const MemoryStore& store, const EpisodeEncoder& encoder) {
  const MemoryHeader& h = store.header();
  if (h.model_fingerprint != encoder.fingerprint() || h.latent_dim != encoder.latent_dim()) {
    std::string built = "model '" + h.model_name + "' (fingerprint " + h.model_fingerprint;
    if (!h.model_checkpoint.empty()) built += ", checkpoint " + h.model_checkpoint;
    built += ")";
    throw Error("model " + encoder.checkpoint().string() + " (fingerprint " + encoder.fingerprint() +
                ") does not match memory '" + store.path().string() + "', which was built with " + built);
  }
}

Recaller Recaller::open(const std::filesystem::path& memory,
                        const std::optional<std::filesystem::path>& checkpoint, const torch::Device& device) {
  Memory mem = Memory::open(memory);
  std::filesystem::path ckpt;
  if (checkpoint) {
    ckpt = *checkpoint;
  } else {
    ckpt = mem.header().model_checkpoint;
    if (ckpt.empty())
      throw Error("memory '" + mem.store().path().string() + "' records no checkpoint; pass --model");
    std::error_code ec;
    if (!std::filesystem::exists(ckpt, ec))
      throw Error("memory '" + mem.store().path().string() + "' was built with checkpoint " + ckpt.string() +
                  " (fingerprint " + mem.header().model_fingerprint +
                  "), which no longer exists; pass --model with that model");
  }
  return Recaller(std::move(mem), EpisodeEncoder::load(ckpt, device));
}

Recaller::Recaller(Memory memory, EpisodeEncoder encoder)
    : memory_(std::move(memory)), encoder_(std::move(encoder)) {
  check_model_matches(memory_.store(), encoder_);
}

std::vector<Match> Recaller::recall(const Clip& clip, const RecallOptions& opt) {
  return memory_.recall(encoder_.encode(clip), opt);
}

Clip Recaller::read_query(const std::filesystem::path& source) {
  SampleOptions s = encoder_.sample_options();
  if (is_image_file(source)) {
    s.frames = static_cast<int>(encoder_.options().frames_in());
    return read_still(source, s);
  }
  return read_clip(source, s);
}

std::vector<Match> Recaller::recall_still(const std::filesystem::path& image, const RecallOptions& opt) {
  SampleOptions s = encoder_.sample_options();
  s.frames = static_cast<int>(encoder_.options().frames_in());
  return recall(read_still(image, s), opt);
}

std::vector<Match> Recaller::recall_source(const std::filesystem::path& source, const RecallOptions& opt,
                                           Clip* query) {
  Clip c = read_query(source);
  auto m = recall(c, opt);
  if (query) *query = std::move(c);
  return m;
}

}  // namespace episodic

// episodic/memory/memorize.h — encode clips and store them as episodes.
//
// Usage:
//   episodic::EpisodeEncoder enc = episodic::EpisodeEncoder::load("run/ckpt.pt");
//   episodic::MemorizeOptions opt;  opt.batch_size = 16;
//   episodic::MemorizeStats st = episodic::memorize({"/data/20bn-v2"}, enc, "m.db", opt);
//
// Inputs: each path is a video file or a frame folder (one episode; label from
// opt.label), or a dataset root in any layout load_dataset() knows (labels
// from the dataset; opt.label for clips without one). Clips are sampled by
// the training rule (memory/episode_encoder.h), encoded in batches with a
// progress bar, and each batch is stored in one transaction with its key
// frames. The next batch is decoded on a second thread while the model
// encodes the current one (bench/memorize_bench measures the overlap). Sources already stored (same path and segment) are skipped, so an
// interrupted run (even SIGKILL) is completed by running it again. A clip that
// fails to read is reported in the stats and skipped. `memory` is a file or a
// postgresql:// connection string (memory/memory_store.h); several processes
// may memorise into one memory at once (a source is stored once). When a
// PostgreSQL server restarts (or the network drops) under the run, each
// batch reconnects with back-off for up to 30 s, printing one line when the
// connection is lost and one when it is back; the batch in flight is stored
// whole or run again, never half or twice (MemoryStore::insert_batch).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "data/clip_list.h"
#include "memory/episode_encoder.h"
#include "memory/key_frames.h"

namespace episodic {

struct MemorizeOptions {
  /// Dataset layout for dataset roots ("auto" detects; see DatasetOptions).
  std::string format = "auto";
  /// Label for episodes whose source has none ("" = unlabelled).
  std::string label;
  /// Only clips of this split of a dataset root ("train", "validation", …;
  /// "" = every clip). Single files and frame folders are always taken.
  std::string split;
  /// Clips encoded and committed together (one transaction per batch).
  int batch_size = 16;
  /// Centre square crop before resizing (as for 20BN).
  bool center_crop = false;
  KeyFrameOptions key_frames;
  /// Show a progress bar on stderr.
  bool progress = true;
  /// The robot or site that recorded the clips (stored with each episode).
  std::string robot;
};

struct MemorizeStats {
  int64_t stored = 0;                ///< new episodes
  int64_t skipped = 0;               ///< already in the memory
  std::vector<UnusableClip> failed;  ///< unreadable or unusable clips, with reasons
};

/// The clips `inputs` name (see above), in order; duplicates removed.
ClipList resolve_inputs(const std::vector<std::filesystem::path>& inputs, const MemorizeOptions& opt);

MemorizeStats memorize(const std::vector<std::filesystem::path>& inputs, EpisodeEncoder& encoder,
                       const std::filesystem::path& memory, const MemorizeOptions& opt);

}  // namespace episodic

// episodic/memory/reencode.h — a memory encoded again with a new model.
//
// Usage:
//   episodic::EpisodeEncoder enc = episodic::EpisodeEncoder::load("runs/b/model.pt");
//   episodic::ReencodeOptions o;  o.out = "robot-b.db";
//   episodic::ReencodeStats st = episodic::reencode("robot.db", enc, o);
//   st.encoded, st.missing            // the episodes whose source is gone
//
// Every episode of the memory is read again from its source (the same
// segment) and encoded with the new model, the way memorize encodes (the
// training rule, batches of opt.batch_size, decoding overlapped with
// encoding, key frames made again at the new model's size, a progress bar).
// The episode keeps its id, label, split, clip id, segment, robot and
// creation time. The latents go into a memory of the new model only (its
// header: fingerprint, checkpoint, latent size), so two models' latents are
// never in one memory or one index; `serve` and `watch` opened on it after a
// restart load the new checkpoint the memory records.
//
// Where they go:
// * opt.out given: that memory (a file or a PostgreSQL database; created, or
//   completed when it holds an earlier run's partial output of the same
//   model). The source memory is left as it is: episodes whose source is
//   gone stay there, under the old model.
// * no opt.out (a SQLite file only): a new file `<db>.reencode-<fp>.db` is
//   filled and then renamed onto the memory; the old memory is kept as
//   `<db>.model-<old fp>.db` (every episode, under the old model, the gone
//   sources' included) unless opt.drop_missing. Stop the writers (memorize,
//   watch) first: episodes committed to the old memory during the run are
//   encoded before the rename, but one committed during the rename itself
//   would stay in the old file only.
// Episodes whose source cannot be read are reported (ReencodeStats::missing,
// with the reason) and left out of the new memory. A run killed at any
// moment (kill -9) loses nothing: each batch is one transaction of the new
// memory, the old one is only read until the final rename, and running the
// same command again skips what was stored and completes the rest.
// Thread-safety: the function opens its own stores.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "memory/episode_encoder.h"
#include "memory/key_frames.h"

namespace episodic {

struct ReencodeOptions {
  /// The new memory ("" = replace the memory in place; see above).
  std::string out;
  /// In place: remove the old memory (and so the episodes whose source is
  /// gone) instead of keeping it beside the new one.
  bool drop_missing = false;
  /// Episodes encoded and committed together.
  int batch_size = 16;
  KeyFrameOptions key_frames;
  bool progress = true;
};

struct ReencodeMissing {
  int64_t id = 0;
  std::string source, reason;
};

struct ReencodeStats {
  int64_t episodes = 0;  ///< in the memory when the run started (and any added during it)
  int64_t encoded = 0;   ///< stored by this run
  int64_t skipped = 0;   ///< already in the new memory (an earlier run's)
  std::vector<ReencodeMissing> missing;
  std::string memory;    ///< where the new latents are (opt.out or the memory's own path)
  std::string kept_old;  ///< in place: the old memory's new name ("" when dropped or not in place)
};

/// Error when the memory is already of `encoder`'s model, when opt.out is
/// the memory itself or of a third model, or when an in-place run is asked
/// for a PostgreSQL memory.
ReencodeStats reencode(const std::string& memory, EpisodeEncoder& encoder, const ReencodeOptions& opt);

}  // namespace episodic

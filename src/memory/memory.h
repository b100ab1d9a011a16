// episodic/memory/memory.h — recall from a memory by latent vectors.
//
// Usage:
//   episodic::Memory mem = episodic::Memory::open("robot.db");
//   episodic::RecallOptions opt;  opt.top = 3;  opt.pca = "class-mean:50";
//   std::vector<episodic::Match> m = mem.recall(latent, opt);   // latent: [latent_dim]
//   m[0].id, m[0].label, m[0].score, m[0].source, m[0].key_frames
//
// A Memory is a MemoryStore plus the Searcher (memory/searcher.h, the one
// recall engine) built from a snapshot of it: the optional PCA transform
// (fitted on the memory's own latents, stored in the database and refitted
// when the memory changes) and the index (exact; FAISS IVF saved beside a
// SQLite file as `<db>.index/ivf-<metric>-<pca>-<stamp>.faiss`, kept in
// memory only for a PostgreSQL memory; HNSW saved as
// `<index folder>/hnsw-<metric>-<pca>-rev<seq>.hnsw` (+ `.json`), where the
// index folder is `<db>.index` for a SQLite file and
// `$XDG_CACHE_HOME/episodic/index/<hash of server, memory>` (or
// `~/.cache/...`) for a PostgreSQL memory).
// Both are built lazily on the first recall and rebuilt when the memory's
// content stamp changes, so a recall running beside a memorise sees every
// batch committed before it started. An HNSW graph without PCA is not
// rebuilt: the episodes added and removed since it was saved (the change log,
// MemoryStore::changes_since) are applied to it and it is saved again; a
// saved graph that is damaged, of another memory, or whose log does not
// reach back, is rebuilt from the episodes (never searched). The filter
// (RecallOptions::filter) runs inside the search over the whole memory's
// index, so filtered recalls share the saved indexes.
// Recalling by clip or still image (which needs the model) is in
// memory/recall.h; this header is torch-free.
// Thread-safety: one Memory per thread.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "memory/latent_index.h"
#include "memory/memory_store.h"
#include "memory/pca.h"
#include "memory/searcher.h"

namespace episodic {

struct RecallOptions {
  /// Matches per query.
  int64_t top = 3;
  Metric metric = Metric::kCosine;
  /// "none", "K" (plain PCA to K components) or "class-mean:K" (the paper's
  /// PCA on the class-mean latents; needs labelled episodes of >= 2 classes).
  std::string pca = "none";
  /// "exact", "ivf" (approximate), "hnsw" (approximate, kept up to date as
  /// episodes come and go) or "auto": exact below kAutoHnswMinBytes of
  /// latents (after PCA), hnsw from there.
  std::string index = "exact";
  /// IVF cells visited per query (0 = the index's default).
  int64_t nprobe = 0;
  /// Load each match's key frames.
  bool key_frames = true;
  /// Which episodes may be recalled (`recall --robot` sets filter.robot).
  RecallFilter filter;
};

struct Match {
  int rank = 0;     ///< 1-based
  int64_t id = 0;   ///< episode id
  float score = 0;  ///< cosine similarity or Euclidean distance
  std::string label, clip_id, source;
  std::optional<double> start_s, end_s;
  std::string robot;  ///< the robot or site that recorded it ("" = unknown)
  std::string split, created_at;
  std::vector<KeyFrame> key_frames;
};

class Memory {
 public:
  /// Opens the memory at `path`, a file or a connection string (read-write
  /// when possible, so fitted transforms can be stored; read-only otherwise).
  /// Errors as MemoryStore::open.
  static Memory open(const std::filesystem::path& path);

  MemoryStore& store() { return *store_; }
  const MemoryHeader& header() const { return store_->header(); }

  /// latent: [latent_dim] → up to opt.top matches, best first (fewer when the
  /// memory holds fewer episodes).
  std::vector<Match> recall(const std::vector<float>& latent, const RecallOptions& opt);
  /// latents: [n, latent_dim] row-major, one batched search.
  std::vector<std::vector<Match>> recall_batch(const float* latents, int64_t n, const RecallOptions& opt);

  /// The transform for `spec` fitted on the memory's current content; loaded
  /// from the database when stored for the current content, fitted (and
  /// stored when writable) otherwise. std::nullopt for "none".
  std::optional<Pca> transform(const PcaSpec& spec);

  /// The searcher `opt` recalls with, for the memory's current content
  /// (built, loaded or brought up to date first when needed). Valid until
  /// the next call on this Memory.
  const Searcher& searcher(const RecallOptions& opt);

  Memory(Memory&&) noexcept;
  Memory& operator=(Memory&&) noexcept;
  ~Memory();

 private:
  Memory(std::unique_ptr<MemoryStore> store, bool writable);
  std::optional<Pca> transform(const PcaSpec& spec, const MemorySnapshot& snapshot);

  std::unique_ptr<MemoryStore> store_;
  bool writable_ = false;
  std::string key_;  ///< what searcher_ was built for, content stamp included
  std::unique_ptr<Searcher> searcher_;
};

}  // namespace episodic

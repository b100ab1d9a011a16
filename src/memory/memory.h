// episodic/memory/memory.h — recall from a memory by latent vectors.
//
// Usage:
//   episodic::Memory mem = episodic::Memory::open("robot.db");
//   episodic::RecallOptions opt;  opt.top = 3;  opt.pca = "class-mean:50";
//   std::vector<episodic::Match> m = mem.recall(latent, opt);   // latent: [latent_dim]
//   m[0].id, m[0].label, m[0].score, m[0].source, m[0].key_frames
//
// A Memory is a MemoryStore plus the search structures built from it: the
// optional PCA transform (fitted on the memory's own latents, stored in the
// database and refitted when the memory changes) and the index (exact, or FAISS
// IVF saved beside a SQLite file as `<db>.index/ivf-<metric>-<pca>-<stamp>.faiss`;
// kept in memory only for a PostgreSQL memory).
// Both are built lazily on the first recall and rebuilt when the memory's
// content stamp changes, so a recall running beside a memorise sees every
// batch committed before it started.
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

namespace episodic {

struct RecallOptions {
  /// Matches per query.
  int64_t top = 3;
  Metric metric = Metric::kCosine;
  /// "none", "K" (plain PCA to K components) or "class-mean:K" (the paper's
  /// PCA on the class-mean latents; needs labelled episodes of >= 2 classes).
  std::string pca = "none";
  /// "exact" or "ivf" (approximate; for large memories).
  std::string index = "exact";
  /// IVF cells visited per query (0 = the index's default).
  int64_t nprobe = 0;
  /// Load each match's key frames.
  bool key_frames = true;
  /// Only episodes recorded by this robot or site ("" = every episode).
  std::string robot;
};

struct Match {
  int rank = 0;            ///< 1-based
  int64_t id = 0;          ///< episode id
  float score = 0;         ///< cosine similarity or Euclidean distance
  std::string label, clip_id, source;
  std::optional<double> start_s, end_s;
  std::string robot;       ///< the robot or site that recorded it ("" = unknown)
  std::vector<KeyFrame> key_frames;
};

/// A parsed --pca value.
struct PcaSpec {
  enum Kind { kNone, kPlain, kClassMean } kind = kNone;
  int64_t components = 0;
  /// Canonical text: "none", "pca:K", "class-mean:K".
  std::string name() const;
};
/// Parses "none", "K", "pca:K" or "class-mean:K"; throws Error otherwise.
PcaSpec parse_pca_spec(const std::string& text);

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
  std::vector<std::vector<Match>> recall_batch(const float* latents, int64_t n,
                                               const RecallOptions& opt);

  /// The transform for `spec` fitted on the memory's current content; loaded
  /// from the database when stored for the current content, fitted (and
  /// stored when writable) otherwise. std::nullopt for "none".
  std::optional<Pca> transform(const PcaSpec& spec);

  Memory(Memory&&) noexcept;
  Memory& operator=(Memory&&) noexcept;
  ~Memory();

 private:
  struct Cache;
  Memory(std::unique_ptr<MemoryStore> store, bool writable);
  void prepare(const RecallOptions& opt);

  std::unique_ptr<MemoryStore> store_;
  bool writable_ = false;
  std::unique_ptr<Cache> cache_;
};

/// The folder where a memory's approximate indexes are kept: "<db>.index".
std::filesystem::path index_folder(const std::filesystem::path& db);

}  // namespace episodic

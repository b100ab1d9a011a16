// episodic/memory/memory_store.h — the episodes of a memory, in one SQLite file.
//
// Usage:
//   episodic::MemoryHeader h;  h.latent_dim = 2000;  h.model_fingerprint = fp;
//   h.model_checkpoint = "/runs/a/ckpt.pt";  h.model_name = "paper-128";
//   auto store = episodic::MemoryStore::create_or_open("robot.db", h);
//   std::vector<episodic::NewEpisode> batch = ...;
//   std::vector<int64_t> ids = store.insert_batch(batch);   // one transaction
//   std::optional<episodic::Episode> e = store.get(ids[0], /*key_frames=*/true);
//   episodic::LatentTable t = store.latents();              // for an index
//
// The schema is specified in docs/memory-schema.md. The file is a SQLite
// database in WAL mode with PRAGMA application_id = kMemoryApplicationId and
// PRAGMA user_version = kMemorySchemaVersion; open() refuses a file that is
// not SQLite, a SQLite file of another application, or another schema version,
// with a one-line Error naming the file.
//
// Durability: each insert_batch()/remove() is one transaction with
// synchronous=FULL, so a process killed at any moment keeps every batch that
// returned, and loses nothing else (a half-done batch is rolled back).
// Concurrency: any number of readers (other processes too) may read while one
// writer writes; a writer waits up to `busy_timeout_ms` for another.
// Thread-safety: one MemoryStore object per thread (SQLite connection).
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace episodic {

/// 'EPIM' — identifies an episodic memory among SQLite files.
constexpr int32_t kMemoryApplicationId = 0x4550494D;
constexpr int kMemorySchemaVersion = 1;

/// What a memory was built with; fixed when the memory is created.
struct MemoryHeader {
  int64_t latent_dim = 0;         ///< floats per latent (2000 for paper-128)
  std::string model_fingerprint;  ///< model_fingerprint() of the encoder
  std::string model_checkpoint;   ///< absolute path of the checkpoint used
  std::string model_name;         ///< preset/options name, for messages
  std::string model_options_json; ///< the model's hyper-parameters
  int frames_in = 5;              ///< frames the encoder reads
  int frames_out = 5;             ///< frames the prediction decoder emits
  int image_size = 128;           ///< model input H = W
  std::string created_at;         ///< ISO 8601 UTC, set by create
};

/// One small encoded picture of an episode (to show it without its source).
struct KeyFrame {
  int index = 0;           ///< frame index within the sampled clip
  std::string format;      ///< "jpg" or "png"
  std::string bytes;       ///< the encoded image file
};

/// What memorize stores for one clip.
struct NewEpisode {
  std::string source;                    ///< video file or frame folder (absolute)
  std::optional<double> start_s, end_s;  ///< segment
  std::string clip_id;                   ///< the dataset's id, or the file name
  std::string label;                     ///< empty when unknown
  std::string split;                     ///< dataset split, or ""
  std::vector<float> latent;             ///< [latent_dim]
  std::vector<KeyFrame> key_frames;
};

struct Episode {
  int64_t id = 0;
  std::string source;
  std::optional<double> start_s, end_s;
  std::string clip_id, label, split;
  std::vector<float> latent;           ///< [latent_dim]
  std::string model_fingerprint;
  std::string created_at;              ///< ISO 8601 UTC
  std::vector<KeyFrame> key_frames;    ///< empty unless asked for
};

/// All latents of a memory, for building an index or exporting.
struct LatentTable {
  int64_t dim = 0;
  std::vector<int64_t> ids;            ///< [n] episode ids, ascending
  std::vector<std::string> labels;     ///< [n] ("" when unknown)
  std::vector<float> data;             ///< [n, dim] row-major
  int64_t size() const { return static_cast<int64_t>(ids.size()); }
};

/// The key identifying a source segment: re-memorising it is skipped.
std::string source_key(const std::string& source, std::optional<double> start_s,
                       std::optional<double> end_s);

class MemoryStore {
 public:
  struct Options {
    /// Open read-only (recall, info, export): never writes, not even WAL setup.
    bool read_only = false;
    /// How long to wait for a lock held by another process (ms).
    int busy_timeout_ms = 30000;
  };

  /// Opens an existing memory. Throws Error naming the file when it is
  /// missing, not SQLite, not a memory, of another schema version, or corrupt.
  static MemoryStore open(const std::filesystem::path& path, const Options& opt);
  static MemoryStore open(const std::filesystem::path& path) { return open(path, Options{}); }
  /// Creates a new memory with `header`, or opens an existing one and checks
  /// that its latent_dim and model fingerprint equal header's (Error naming
  /// the model the memory was built with otherwise).
  static MemoryStore create_or_open(const std::filesystem::path& path, const MemoryHeader& header);

  const std::filesystem::path& path() const;
  const MemoryHeader& header() const;
  int64_t size() const;

  /// True when an episode with this source_key() is stored.
  bool contains(const std::string& key) const;
  /// Stores the batch in one transaction; returns the new ids in order.
  /// Throws Error (storing nothing) for a latent of the wrong size.
  std::vector<int64_t> insert_batch(const std::vector<NewEpisode>& batch);
  /// std::nullopt when no episode has this id.
  std::optional<Episode> get(int64_t id, bool with_key_frames) const;
  /// Every episode without latents or key frames, by ascending id.
  std::vector<Episode> list() const;
  LatentTable latents() const;
  /// Removes the episode (and its key frames); false when the id is absent.
  bool remove(int64_t id);

  /// A stamp that changes whenever episodes are added or removed
  /// (count, highest id, and a running change counter).
  std::string content_stamp() const;

  /// Named blobs stored with the memory (fitted transforms), with the
  /// content_stamp() they were made for.
  struct Blob {
    std::string stamp;
    std::string bytes;
  };
  std::optional<Blob> get_blob(const std::string& name) const;
  void put_blob(const std::string& name, const Blob& blob);

  /// Full integrity check (PRAGMA integrity_check); "ok" or the problems.
  std::string integrity_check() const;

  MemoryStore(MemoryStore&&) noexcept;
  MemoryStore& operator=(MemoryStore&&) noexcept;
  ~MemoryStore();

  struct Impl;  ///< opaque (the SQLite connection)

 private:
  explicit MemoryStore(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// Current time as ISO 8601 UTC, e.g. "2026-12-14T20:01:02Z".
std::string utc_now_iso();

}  // namespace episodic

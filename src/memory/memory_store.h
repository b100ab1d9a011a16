// episodic/memory/memory_store.h — the episodes of a memory, in one SQLite
// file or in a PostgreSQL database shared by a fleet.
//
// Usage:
//   episodic::MemoryHeader h;  h.latent_dim = 2000;  h.model_fingerprint = fp;
//   h.model_checkpoint = "/runs/a/ckpt.pt";  h.model_name = "paper-128";
//   auto store = episodic::MemoryStore::create_or_open("robot.db", h);
//   // or: create_or_open("postgresql://robot@db.lab:5432/memory", h)
//   std::vector<episodic::NewEpisode> batch = ...;
//   std::vector<int64_t> ids = store.insert_batch(batch);   // one transaction
//   std::optional<episodic::Episode> e = store.get(ids[0], /*key_frames=*/true);
//   episodic::LatentTable t = store.latents();              // for an index
//
// Where a memory lives is its *locator* (parse_memory_locator): a file path
// (SQLite), or a PostgreSQL connection string `postgresql://...` /
// `postgres://...` (libpq URI syntax, e.g. `postgresql://robot@host:5432/db`
// or `postgresql:///db?host=/run/postgresql`). Any other `scheme://` (and a
// malformed `postgresql:` form) is refused with a one-line Error; it is never
// taken for a file name. The password comes from the connection string,
// PGPASSWORD or ~/.pgpass (libpq's rules) and is never printed: path() and
// every message show the locator with the password replaced by `***`.
//
// The schema is specified in docs/memory-schema.md; both backends hold the
// same tables with the same meaning. A SQLite file is in WAL mode with PRAGMA
// application_id = kMemoryApplicationId and PRAGMA user_version = its schema
// version; a PostgreSQL memory keeps both in its `meta` table. open() refuses
// a file that is not SQLite, a database of another application, or a newer
// schema version, with a one-line Error naming the memory. An older version is
// migrated when the memory is opened for writing (one transaction; recorded in
// meta as `migration/N`, see migrations()); opened read-only, it is read as it
// is and left unchanged.
//
// Durability: each insert_batch()/remove()/remove_batch() is one transaction (SQLite
// synchronous=FULL; PostgreSQL commit), so a process killed at any moment
// keeps every batch that returned, and loses nothing else (a half-done batch
// is rolled back). Batches are serialised (one writer at a time, others wait),
// so episode ids and change_seq() grow in commit order.
// Concurrency: any number of readers (other processes too) may read while
// writers write; a reader never sees half a batch. SQLite: a writer waits up
// to `busy_timeout_ms` for another. PostgreSQL: a dropped connection (server
// restart, network, the backend terminated) is re-established, with back-off
// (100 ms doubling to 2 s), for up to `reconnect_timeout_ms`, and the call's
// transaction is run again from its start (the server rolled the interrupted
// one back, so a batch is all or nothing). A batch or remove whose COMMIT was
// sent but not answered is looked up by its transaction id (txid_status)
// after reconnecting: committed, it returns what it stored; otherwise it runs
// again. Past the deadline the call throws MemoryUnavailable.
// Thread-safety: one MemoryStore object per thread (one connection each).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "util/error.h"

namespace episodic {

/// The memory's database server cannot be reached now (PostgreSQL restarting,
/// the network down) and did not come back within `reconnect_timeout_ms`.
/// Nothing was stored by the failed call unless its message says the commit
/// is in doubt (then storing the batch again is safe: sources are stored
/// once). Retrying later may succeed; `episodic serve` answers 503.
class MemoryUnavailable : public Error {
 public:
  using Error::Error;
};

/// 'EPIM' — identifies an episodic memory among SQLite files.
constexpr int32_t kMemoryApplicationId = 0x4550494D;
/// The schema version this build writes (and the newest it reads).
/// 1: the first memory; 2: episodes.robot (provenance) and the change log;
/// 3: episodes.start_frame / end_frame (the frame range of a segment);
/// 4: alerts (saved queries) and meta 'alerts_revision'.
constexpr int kMemorySchemaVersion = 4;

/// Where a memory lives: a SQLite file or a PostgreSQL database.
struct MemoryLocator {
  enum class Kind { kSqliteFile, kPostgres };
  Kind kind = Kind::kSqliteFile;
  std::string text;     ///< as given (a connection string may hold a password)
  std::string display;  ///< for messages: any password replaced by "***"
  bool is_file() const { return kind == Kind::kSqliteFile; }
};

/// Parses a --memory argument. `postgresql://` and `postgres://` (any case)
/// are PostgreSQL connection strings; a text with another URI scheme
/// (`xyz://...`), or `postgresql:`/`postgres:` without `//`, throws a one-line
/// Error; anything else is a file path.
MemoryLocator parse_memory_locator(const std::string& text);
/// `text` with a password (URI user info or `password=` parameter) replaced
/// by "***"; other texts are returned unchanged.
std::string redact_locator(const std::string& text);

/// What a memory was built with; fixed when the memory is created.
struct MemoryHeader {
  int64_t latent_dim = 0;          ///< floats per latent (2000 for paper-128)
  std::string model_fingerprint;   ///< model_fingerprint() of the encoder
  std::string model_checkpoint;    ///< absolute path of the checkpoint used
  std::string model_name;          ///< preset/options name, for messages
  std::string model_options_json;  ///< the model's hyper-parameters
  int frames_in = 5;               ///< frames the encoder reads
  int frames_out = 5;              ///< frames the prediction decoder emits
  int image_size = 128;            ///< model input H = W
  std::string created_at;          ///< ISO 8601 UTC, set by create
};

/// One small encoded picture of an episode (to show it without its source).
struct KeyFrame {
  int index = 0;       ///< frame index within the sampled clip
  std::string format;  ///< "jpg" or "png"
  std::string bytes;   ///< the encoded image file
};

/// What memorize stores for one clip.
struct NewEpisode {
  std::string source;                    ///< video file or frame folder (absolute)
  std::optional<double> start_s, end_s;  ///< segment
  /// Frames [start_frame, end_frame) of the source the segment covers, when
  /// known (episodic watch); not part of the idempotency key.
  std::optional<int64_t> start_frame, end_frame;
  std::string clip_id;        ///< the dataset's id, or the file name
  std::string label;          ///< empty when unknown
  std::string split;          ///< dataset split, or ""
  std::vector<float> latent;  ///< [latent_dim]
  std::vector<KeyFrame> key_frames;
  std::string robot;  ///< robot or site that recorded it ("" = unknown)
  /// Copying a memory only: keep this id and creation time (a new episode
  /// leaves both unset; the store assigns the next id and the current time).
  std::optional<int64_t> id;
  std::string created_at;
};

struct Episode {
  int64_t id = 0;
  std::string source;
  std::optional<double> start_s, end_s;
  std::optional<int64_t> start_frame, end_frame;  ///< schema 3; unset when unknown
  std::string clip_id, label, split;
  std::vector<float> latent;  ///< [latent_dim]
  std::string model_fingerprint;
  std::string created_at;            ///< ISO 8601 UTC
  std::vector<KeyFrame> key_frames;  ///< empty unless asked for
  std::string robot;                 ///< robot or site that recorded it ("" = unknown)
};

/// A saved query ("tell me when this happens again", schema 4): every
/// episode committed after it is scored against it (cosine similarity of the
/// latents, memory/alerts.h) and announced when score >= min_score and the
/// episode is in its scope. The latent is the query's as its model encoded
/// it; it is only comparable with the latents of that model, so an alert
/// whose fingerprint is not the memory's is kept but never checked.
struct Alert {
  std::string name;               ///< unique per memory; 1..128 printable characters
  std::vector<float> latent;      ///< [latent_dim] the query's latent (not normalised)
  std::string model_fingerprint;  ///< of the encoder that made `latent`
  double min_score = 0;           ///< announce episodes with cosine >= this, in [-1, 1]
  std::string label;              ///< scope: only episodes of this label ("" = any)
  std::string robot;              ///< scope: only episodes this robot recorded ("" = any)
  std::string source_prefix;      ///< scope: only sources starting with this ("" = any)
  std::string query;              ///< what the query was, for people ("door.webm", "episode 12")
  std::string created_at;         ///< ISO 8601 UTC; add_alert sets it when empty
};

/// Why `name` cannot name an alert (it must be 1 to 128 characters, none a
/// control character or '/', so it can stand in a URL path), or "" when it can.
std::string alert_name_problem(const std::string& name);

/// All latents of a memory, for building an index or exporting.
struct LatentTable {
  int64_t dim = 0;
  std::vector<int64_t> ids;         ///< [n] episode ids, ascending
  std::vector<std::string> labels;  ///< [n] ("" when unknown)
  std::vector<std::string> robots;  ///< [n] ("" when unknown)
  std::vector<float> data;          ///< [n, dim] row-major
  int64_t size() const { return static_cast<int64_t>(ids.size()); }
};

/// The key identifying a source segment: re-memorising it is skipped.
std::string source_key(const std::string& source, std::optional<double> start_s, std::optional<double> end_s);

/// One entry of a memory's change log: an episode added or removed by the
/// transaction that brought change_seq() to `seq`.
struct MemoryChange {
  int64_t seq = 0;
  int64_t id = 0;
  bool removed = false;  ///< false: added
};

/// What changed after a given change_seq(); see MemoryStore::changes_since().
struct MemoryChanges {
  int64_t seq = 0;                    ///< the memory's change_seq() these bring a follower to
  bool reset = false;                 ///< the log does not reach back: reload everything
  std::vector<MemoryChange> changes;  ///< in commit order (empty when reset)
};

class MemoryStore {
 public:
  struct Options {
    /// Open read-only (recall, info, export): never writes, not even WAL setup.
    bool read_only = false;
    /// How long to wait for a lock held by another process (ms).
    int busy_timeout_ms = 30000;
    /// PostgreSQL: how long to keep re-establishing a dropped connection
    /// before a call fails (ms; 0 = fail at once).
    int reconnect_timeout_ms = 30000;
    /// PostgreSQL: told, in one line without any password, when the
    /// connection drops ("lost the connection to memory '…' (why);
    /// reconnecting (a call waits up to 30 s for it)") and when it is back ("reconnected to
    /// memory '…' after 1.2 s"), once per outage. Called on the thread of the
    /// call that found it. Empty: silent.
    std::function<void(const std::string&)> on_reconnect;
  };
  /// The options of a reader (recall, info, export, a test's check):
  /// read_only, the other fields at their defaults.
  static Options read_only() {
    Options o;
    o.read_only = true;
    return o;
  }

  /// Opens an existing memory at `path`, a locator (see parse_memory_locator;
  /// a connection string travels in the path unchanged). Throws Error naming
  /// the memory when it is missing, not SQLite, not a memory, of a newer
  /// schema version, unreachable, or corrupt.
  static MemoryStore open(const std::filesystem::path& path, const Options& opt);
  static MemoryStore open(const std::filesystem::path& path) { return open(path, Options{}); }
  /// Creates a new memory with `header`, or opens an existing one and checks
  /// that its latent_dim and model fingerprint equal header's (Error naming
  /// the model the memory was built with otherwise). A PostgreSQL database
  /// must exist; the memory's tables are created in it.
  static MemoryStore create_or_open(const std::filesystem::path& path, const MemoryHeader& header);
  static MemoryStore create_or_open(const std::filesystem::path& path, const MemoryHeader& header,
                                    const Options& opt);

  /// The memory for messages: a file path, or the connection string with its
  /// password replaced by "***" (never the password).
  const std::filesystem::path& path() const;
  const MemoryLocator& locator() const;
  /// The schema version of the memory as opened (kMemorySchemaVersion, or an
  /// older one when an old memory was opened read-only).
  int schema_version() const;
  /// The migrations recorded in the memory, e.g. {"2": "2026-12-16T15:40:00Z from version 1"}.
  std::map<std::string, std::string> migrations() const;
  const MemoryHeader& header() const;
  int64_t size() const;

  /// True when an episode with this source_key() is stored.
  bool contains(const std::string& key) const;
  /// Stores the batch in one transaction; returns the new ids in order, -1
  /// for an episode whose source_key() is already stored (skipped).
  /// Throws Error (storing nothing) for a latent of the wrong size.
  std::vector<int64_t> insert_batch(const std::vector<NewEpisode>& batch);
  /// std::nullopt when no episode has this id.
  std::optional<Episode> get(int64_t id, bool with_key_frames) const;
  /// Every episode without latents or key frames, by ascending id.
  std::vector<Episode> list() const;
  LatentTable latents() const;
  /// Removes the episode (and its key frames); false when the id is absent.
  bool remove(int64_t id);
  /// Removes the episodes (and their key frames) in one transaction: all or
  /// none (a process killed during it removes nothing), one change_seq()
  /// step, and every removed id in the change log (so followers drop them).
  /// Ids not stored are skipped. Returns how many were removed.
  int64_t remove_batch(const std::vector<int64_t>& ids);
  /// Gives the space of removed episodes back to the file system where the
  /// store can: SQLite runs VACUUM, which rewrites the file (it needs free
  /// disk as large as the file, waits up to busy_timeout_ms for other
  /// connections' transactions, and keeps every episode, id and the change
  /// log). PostgreSQL does nothing: its autovacuum makes the space of
  /// deleted rows reusable by the server, and only an administrator's
  /// VACUUM FULL (an exclusive lock on the fleet's tables) shrinks its files.
  /// Returns true when the file was compacted now.
  bool vacuum();
  /// Bytes the memory takes on disk: the SQLite file and its WAL; for
  /// PostgreSQL its tables with their indexes and TOAST
  /// (pg_total_relation_size).
  int64_t disk_bytes() const;

  /// A stamp that changes whenever episodes are added or removed
  /// (count, highest id, and a running change counter).
  std::string content_stamp() const;

  /// Followers (a long-running reader keeping its own index, e.g. `serve`):
  ///
  ///   int64_t seq = store.change_seq();        // first, then
  ///   LatentTable t = store.latents();         // the snapshot to index
  ///   for (;;) {
  ///     store.wait_for_change(seq, 1000);      // returns early on a change
  ///     MemoryChanges c = store.changes_since(seq);
  ///     if (c.reset) { /* reload: latents() */ } else { /* apply c.changes in order */ }
  ///     seq = c.seq;
  ///   }
  ///
  /// Reading change_seq() before latents() may replay an addition already in
  /// the snapshot (apply additions by id, idempotently), never miss one.
  /// change_seq() grows by one per committed insert_batch()/remove().
  int64_t change_seq() const;
  /// The episodes added and removed after `seq`, in commit order. `reset` is
  /// set when the log does not reach back to `seq` (a memory migrated from
  /// schema 1 logs from its migration on; one opened read-only at schema 1
  /// has no log).
  MemoryChanges changes_since(int64_t seq) const;
  /// Blocks until change_seq() > seq or `timeout_ms` passed; true when it
  /// changed. PostgreSQL: woken by LISTEN/NOTIFY at each commit (any writer,
  /// any machine). SQLite: polls the file's revision every 20 ms.
  bool wait_for_change(int64_t seq, int timeout_ms) const;

  /// Saved queries (schema 4; an older memory opened read-only has none),
  /// by name.
  std::vector<Alert> alerts() const;
  /// Saves `alert` in one transaction; false (nothing changed) when an alert
  /// of that name exists. Throws Error for an empty or over-long name, a
  /// latent of another size or with a non-finite value, min_score outside
  /// [-1, 1], or a fingerprint other than the memory's (never mixed).
  bool add_alert(const Alert& alert);
  /// Removes the alert; false when there is none of that name.
  bool remove_alert(const std::string& name);
  /// A counter that grows by one with every add_alert()/remove_alert() that
  /// changed something (meta 'alerts_revision'; 0 before schema 4). A
  /// follower rereads alerts() when it moved. Kept apart from change_seq()
  /// on purpose: alerts are not content, so saving one must not make the
  /// content-stamped transforms and index files stale.
  int64_t alerts_seq() const;

  /// Named blobs stored with the memory (fitted transforms), with the
  /// content_stamp() they were made for.
  struct Blob {
    std::string stamp;
    std::string bytes;
  };
  std::optional<Blob> get_blob(const std::string& name) const;
  void put_blob(const std::string& name, const Blob& blob);

  /// PostgreSQL: seconds since the connection was found dropped, while no
  /// call has reconnected since; std::nullopt when it is up (always for a
  /// file). A long-running reader (serve) answers "unavailable" at once then.
  std::optional<double> unreachable_for_s() const;
  /// One attempt to reconnect now, without waiting (true when connected; a
  /// file always is). Reports "reconnected" through on_reconnect.
  bool try_reconnect();

  /// Full integrity check: "ok" or the problems. SQLite: PRAGMA
  /// integrity_check plus the checks below; PostgreSQL (whose pages the server
  /// checks itself): every latent of latent_dim floats and of the memory's
  /// model, key frames non-empty, ids below the id sequence, meta complete.
  std::string integrity_check() const;

  MemoryStore(MemoryStore&&) noexcept;
  MemoryStore& operator=(MemoryStore&&) noexcept;
  ~MemoryStore();

  struct Impl;  ///< opaque (the backend: memory/store_backend.h)

 private:
  explicit MemoryStore(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// Current time as ISO 8601 UTC, e.g. "2026-12-14T20:01:02Z".
std::string utc_now_iso();

}  // namespace episodic

// episodic/service/memory_service.h — the memory as a long-running service:
// one model and one in-memory index shared by many concurrent requests.
//
// Usage (the HTTP layer, service/http_server.h, is the only caller in the tool):
//   episodic::service::ServiceOptions o;  o.memory = "robot.db";
//   auto svc = episodic::service::MemoryService::open(o);     // model + index loaded once
//   episodic::service::RecallParams p;  p.top = 3;  p.label = {"wave"};
//   auto m = svc->recall_latent(latent, p, never_cancelled);  // latent: [latent_dim]
//   auto u = episodic::service::Upload::from_bytes(bytes, "clip.webm", tmp_dir);
//   auto r = svc->recall_upload(u, p, never_cancelled);        // clip, frames archive or image
//   auto ids = svc->memorize({{u, "wave", "cam0/001", ...}}, never_cancelled);
//
// State: the service keeps a snapshot of the memory (episode metadata, the
// latents, and the searchers — memory/searcher.h, the engine `Memory` uses
// too — built from them on first use: PCA transform and exact, ivf or hnsw
// index). A snapshot is immutable once published; a recall holds the snapshot
// it started with, so it never sees a half-written batch. A background thread
// polls MemoryStore::content_stamp() every `poll_ms` and publishes a new
// snapshot when the database changed — batches that other processes
// (`episodic memorize`, another server) commit are seen within poll_ms plus
// the reload time, without a restart.
//
// Database outages (a PostgreSQL memory whose server restarts or crashes):
// the service keeps running on its last snapshot. Requests that need the
// database (a recall's key frames, episode details, memorise, remove) wait up
// to `reconnect_ms` for it and then throw MemoryUnavailable (HTTP 503
// `memory_unavailable`); nothing half-done is stored. The poller logs one
// line when the connection is lost and one when it is back, and then applies
// every change committed in between (its follower reads the change log from
// the sequence it had), so nothing acknowledged is missed.
//
// Writes (memorise, remove) go through one writer connection under one mutex;
// encoding the uploads happens before, in parallel. A memorise returns after
// its batch is committed (synchronous=FULL: it survives kill -9) and the
// snapshot that holds it is published, so a recall after the answer sees it.
//
// Cancellation: every long operation takes a `Cancelled` callback, checked
// between decoding, encoding and searching steps; when it returns true the
// operation throws ServiceError 499 and stops (no write is made after that).
//
// Thread-safety: all public methods may be called concurrently from any
// number of threads. The model runs in a pool of EpisodeEncoder copies (one
// per concurrent encode, at most `encoders`), each used by one thread at a time.
#pragma once

#include <nlohmann/json.hpp>

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "memory/memory_store.h"
#include "service/service_error.h"
#include "service/upload.h"

namespace episodic::service {

/// True when the requester has gone away and the work should stop.
using Cancelled = std::function<bool()>;

struct ServiceOptions {
  /// The memory: a SQLite file or a PostgreSQL connection string (must
  /// exist: `episodic memorize` creates it).
  std::filesystem::path memory;
  /// The model checkpoint; empty = the one the memory records. Must have the
  /// memory's fingerprint.
  std::filesystem::path model;
  /// Encoder copies for concurrent encodes (each holds the model's weights).
  int encoders = 2;
  /// How often the database's content stamp is polled for outside changes.
  int poll_ms = 250;
  /// Where uploads are decoded (per-request folders, removed afterwards).
  std::filesystem::path temp_dir;
  /// Key frames stored per memorised episode.
  int key_frames = 3;
  /// PostgreSQL: how long a request waits for a dropped connection to the
  /// database to come back before it answers 503 `memory_unavailable`. The
  /// poller keeps reconnecting (with back-off) for as long as it takes, then
  /// catches up with everything committed meanwhile.
  int reconnect_ms = 2000;
  /// Where memorised uploads are kept (content-addressed, so reconstruct
  /// and act can read them later). Empty = "<db>.uploads" beside a SQLite
  /// file, "episodic-uploads" in the working folder for PostgreSQL.
  std::filesystem::path uploads_dir;
  /// The index a recall searches unless it asks for another (RecallParams::
  /// index): "exact", "ivf", "hnsw" or "auto" (memory/searcher.h). Built per
  /// snapshot on the first recall that needs it; ivf and hnsw files are
  /// read from and saved to the memory's index folder as the CLI does, and
  /// an HNSW graph (no PCA) is brought up to date from the change log.
  std::string index = "exact";
};

/// What a recall keeps and how it ranks (POST /v1/recall's options).
struct RecallParams {
  int64_t top = 3;                        ///< matches returned, 1..1000
  std::string metric = "cosine";          ///< cosine (higher is better) or euclidean (lower)
  std::string pca = "none";               ///< none | K | class-mean:K (fitted on the memory)
  std::optional<double> score_threshold;  ///< cosine: score >= t; euclidean: distance <= t
  int64_t offset = 0;                     ///< matches skipped before `top` (paging)
  std::vector<std::string> label;         ///< keep only these labels (any of them)
  std::string source_prefix;              ///< keep only sources starting with this
  std::string robot;                      ///< keep only episodes this robot or site recorded
  std::string since, until;               ///< keep created_at in [since, until] (ISO 8601 prefixes)
  bool group_by_source = false;           ///< at most one match (the best) per source
  std::string index;                      ///< exact | ivf | hnsw | auto; "" = ServiceOptions::index
};

struct RecallMatch {
  int rank = 0;  ///< 1-based, after offset
  float score = 0;
  Episode episode;     ///< without latent and key frames
  int key_frames = 0;  ///< number of stored key frames
};

struct RecallResult {
  std::vector<RecallMatch> matches;
  int64_t searched = 0;  ///< episodes in the snapshot searched
  std::string stamp;     ///< the memory's content stamp the recall saw
};

/// Filters of GET /v1/episodes.
struct ListParams {
  int64_t offset = 0, limit = 50;
  std::vector<std::string> label;
  std::string source_prefix, robot, since, until;
};

struct EpisodePage {
  int64_t total = 0;                  ///< episodes passing the filters
  std::vector<RecallMatch> episodes;  ///< score unused
};

/// One clip to memorise.
struct NewUpload {
  Upload upload;
  std::string label;
  std::string source;   ///< empty = the saved upload's path
  std::string clip_id;  ///< empty = the upload's file name
  std::optional<double> start_s, end_s;
  nlohmann::json metadata;  ///< free JSON object, stored with the episode
};

struct MemorizeItem {
  int64_t id = 0;
  bool stored = false;  ///< false: this source segment was already memorised
  std::string source;
};

/// A memorise or remove seen by the service (its own or another process'),
/// or a saved alert that a newly committed episode matched.
struct MemoryEvent {
  int64_t seq = 0;           ///< increasing from 1
  std::string type;          ///< "memorised", "removed" or "alert"
  std::vector<int64_t> ids;  ///< "alert": the one episode that matched
  int64_t episodes = 0;      ///< episodes in the memory afterwards
  // "alert" only (after the "memorised" event of the same episodes):
  std::string alert;               ///< the alert's name
  float score = 0;                 ///< cosine of the episode's latent and the alert's query
  double min_score = 0;            ///< the alert's threshold
  std::optional<Episode> episode;  ///< the episode, without latent and key frames
};

/// POST /v1/alerts' inputs: a name, a threshold, an optional scope, and the
/// query as a stored episode or an upload (clip, frames archive or image).
struct NewAlert {
  std::string name;
  double min_score = 0;
  std::optional<int64_t> episode;  ///< the query is this episode's latent...
  const Upload* upload = nullptr;  ///< ...or this upload's (exactly one of the two)
  std::string label, robot, source_prefix;
};

/// A decoded sequence of frames, encoded for the answer.
struct EncodedFrames {
  std::string content_type;  ///< image/png or video/webm
  std::string bytes;
  std::vector<double> psnr;  ///< per frame, when a ground truth was at hand
};

/// POST /v1/act's inputs.
struct ActParams {
  std::optional<std::array<double, 2>> object;      ///< x, y pixels
  std::optional<std::array<double, 4>> object_box;  ///< x, y, w, h pixels
  std::string pca = "none";
};

class MemoryService {
 public:
  /// Loads the model and the memory, builds the first snapshot and starts the
  /// poller. Throws episodic::Error naming the file for a missing memory or a
  /// model that does not match it.
  static std::unique_ptr<MemoryService> open(const ServiceOptions& options);
  ~MemoryService();

  const MemoryHeader& header() const;
  /// Episodes in the current snapshot.
  int64_t episodes() const;
  /// Bytes held by the current snapshot's latents and indexes.
  int64_t index_bytes() const;
  /// The model's checkpoint path and fingerprint.
  std::string model_checkpoint() const;

  /// latent: [latent_dim]; ServiceError 400 for another size or a non-finite value.
  RecallResult recall_latent(const std::vector<float>& latent, const RecallParams& p,
                             const Cancelled& cancelled);
  /// A clip, frames archive or still image (422 when it cannot be read).
  RecallResult recall_upload(const Upload& upload, const RecallParams& p, const Cancelled& cancelled);
  /// Encodes an upload into its latent [latent_dim] (the query frames).
  std::vector<float> encode_upload(const Upload& upload, const Cancelled& cancelled);
  /// Several latents ([n][latent_dim]) against one snapshot.
  std::vector<RecallResult> recall_batch(const std::vector<std::vector<float>>& latents,
                                         const RecallParams& p, const Cancelled& cancelled);

  EpisodePage list(const ListParams& p) const;
  /// std::nullopt for an unknown id. With latent when asked.
  std::optional<Episode> get(int64_t id, bool with_latent, bool with_key_frames) const;
  /// The free metadata memorised with an episode (null when none).
  nlohmann::json metadata(int64_t id) const;
  /// Key frame k of an episode as PNG; std::nullopt when id or k is unknown.
  std::optional<std::string> key_frame_png(int64_t id, int k) const;

  /// Encodes every upload (ServiceError 422 naming the upload that cannot be
  /// read, nothing stored then), stores the new ones in one transaction and
  /// returns one item per upload, in order.
  std::vector<MemorizeItem> memorize(const std::vector<NewUpload>& uploads, const Cancelled& cancelled);
  /// False when the id is unknown.
  bool remove(int64_t id);

  /// Reconstruction of a stored episode ("png": the frames side by side in
  /// one picture; "webm": a video). 404 for an unknown id.
  EncodedFrames reconstruct(int64_t id, const std::string& format, const Cancelled& cancelled);
  /// Prediction of the frames after a stored episode (id) or an upload.
  EncodedFrames predict(std::optional<int64_t> id, const Upload* upload, const std::string& format,
                        const Cancelled& cancelled);

  /// `episodic act` on a scene picture: recall, extract, adapt. Returns the
  /// plan JSON as the command writes it plus "picture" (data:image/png;base64).
  /// The episode is this service's one recall (its snapshot, its loaded
  /// model), handed to robot::act with its segment: nothing is reopened,
  /// reloaded or recalled again.
  nlohmann::json act(const Upload& scene, const ActParams& p, const Cancelled& cancelled);

  /// Saved alerts ("tell me when this happens again", memory/alerts.h): every
  /// episode committed after an alert is saved (by this service or another
  /// process) is scored against it, one dot product per alert, when the
  /// service takes the episode in; a match (score >= min_score, in scope) is
  /// an "alert" event after the episodes' "memorised" event. Alerts saved by
  /// another process (`episodic memory watch-for`) are picked up within
  /// poll_ms (MemoryStore::alerts_seq()).
  ///
  /// Encodes the query with the service's model and saves the alert.
  /// ServiceError 400 `bad_parameter` naming the field (name, min_score,
  /// episode/upload), 404 `unknown_episode`, 409 `alert_exists` for a name
  /// already saved, 409 `read_only`, 422 `unreadable_upload`.
  Alert add_alert(const NewAlert& a, const Cancelled& cancelled);
  /// The saved alerts, by name (latents included).
  std::vector<Alert> alerts() const;
  /// False when no alert has this name.
  bool remove_alert(const std::string& name);

  /// Events with seq > after, waiting up to timeout_ms for one when there are
  /// none. Returns the newest seq seen in *last_seq.
  std::vector<MemoryEvent> wait_events(int64_t after, int timeout_ms, int64_t* last_seq) const;
  /// Checks the database for outside changes now (the poller does this).
  void refresh();

  struct Impl;

 private:
  explicit MemoryService(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace episodic::service

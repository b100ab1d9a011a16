// episodic/memory/searcher.h — the one recall engine: an immutable searcher
// over one snapshot of a memory.
//
// Usage:
//   auto snap = episodic::MemorySnapshot::read(store);           // one consistent read
//   episodic::SearcherOptions o;  o.pca = parse_pca_spec("class-mean:50");  o.index = "auto";
//   std::optional<Pca> pca = episodic::fit_pca(snap->table, o.pca, "memory 'robot.db'");
//   auto s = episodic::Searcher::build(snap, o, std::move(pca));
//   episodic::RecallFilter f;  f.robot = "arm-2";  f.min_score = 0.5f;
//   std::vector<std::vector<episodic::Hit>> h = s->search(latent.data(), 1, 3, f);
//   h[0][0].id, h[0][0].score, h[0][0].episode->label
//
// A Searcher holds a snapshot (episode metadata and latents, shared), the PCA
// transform fitted on it (none, plain or class-mean: fit_pca), and one index
// over the snapshot's rows after the transform (exact, ivf, hnsw;
// latent_index.h). It never changes once built: any number of threads may
// search it at once, and a new snapshot gets a new Searcher. Memory
// (memory.h: the CLI, `watch --recall`, `act`) and MemoryService (the server)
// both recall through it; open_searcher() reuses and updates the index files
// a memory keeps (memory.h) for either.
//
// The filter runs inside the search where the index allows it (exact: the
// rejected rows are masked in the scan; ivf: FAISS's IDSelector over nprobe /
// p cells for a filter keeping a fraction p; hnsw: a planner between an exact
// scan of the allowed rows and a widened graph search, latent_index.h says
// why), so `top` allowed matches come back whenever the memory holds that
// many, and a selective filter loses no recall. The CLI (`recall --label
// --robot --source --since --until --min-score`), the service and `watch`
// all filter here. min_score, offset and
// distinct_sources act on the ranked allowed matches.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "memory/latent_index.h"
#include "memory/memory_store.h"
#include "memory/pca.h"

namespace episodic {

/// A parsed --pca value.
struct PcaSpec {
  enum Kind { kNone, kPlain, kClassMean } kind = kNone;
  int64_t components = 0;
  /// Canonical text: "none", "pca:K", "class-mean:K".
  std::string name() const;
};
/// Parses "none", "K", "pca:K" or "class-mean:K"; throws Error otherwise.
PcaSpec parse_pca_spec(const std::string& text);

/// `auto` switches from exact search to HNSW when the searched latents fill
/// 256 MiB (33,554 episodes at 2000-d, 174,763 at 384-d). Below it an exact
/// recall streams the latents once, costs less than encoding the query clip
/// and is exact; above it the exact cost grows with the memory while an HNSW
/// query stays flat, and the graph's build is paid once, then updated per
/// episode (docs/index.md: bench/index_bench's measurements of both sides).
constexpr double kAutoHnswMinBytes = 256.0 * 1024 * 1024;
/// The kind `auto` (or an explicit kind, returned as is) resolves to for a
/// memory of `episodes` latents of `dim` floats. Error for an unknown kind.
std::string resolve_index_kind(const std::string& kind, int64_t episodes, int64_t dim);

/// The PCA of `spec` fitted on `table` (std::nullopt for kNone). Error naming
/// `what` (e.g. "memory 'robot.db'") when the memory cannot support it: plain
/// PCA needs >= 2 episodes, class-mean PCA labelled episodes of >= 2 classes.
std::optional<Pca> fit_pca(const LatentTable& table, const PcaSpec& spec, const std::string& what);

/// One consistent read of a memory: the metadata and latents of every
/// episode, as one commit left them.
struct MemorySnapshot {
  int64_t seq = 0;                ///< the store's change_seq() when read (a later commit may show too)
  std::string stamp;              ///< the store's content_stamp() of the rows below
  std::vector<Episode> episodes;  ///< ascending id, without latents and key frames
  LatentTable table;              ///< the same rows' latents
  std::unordered_map<int64_t, size_t> row;  ///< id -> row

  int64_t size() const { return table.size(); }
  /// The episode of `id`, nullptr when it is not in this snapshot.
  const Episode* find(int64_t id) const;
  /// Rebuilds `row` from `episodes`.
  void index_rows();
  /// Reads `store` (again while a writer commits between the reads). Error
  /// naming the memory when it keeps changing.
  static std::shared_ptr<MemorySnapshot> read(MemoryStore& store);
};

/// Which episodes a recall may return. Designed to grow (filtered recall,
/// forgetting): every condition is on an episode's metadata, and an empty
/// field keeps everything.
struct RecallFilter {
  /// Any of these labels ({} = every label).
  std::vector<std::string> labels;
  /// Recorded by this robot or site ("" = every episode).
  std::string robot;
  /// Sources starting with this.
  std::string source_prefix;
  /// created_at in [since, until], ISO 8601 prefixes: until "2026-12-16"
  /// keeps the whole day.
  std::string since, until;
  /// Cosine: score >= min_score; Euclidean: distance <= min_score.
  std::optional<double> min_score;
  /// At most one match (the best) per source.
  bool distinct_sources = false;

  /// True when some episode can be rejected by its metadata.
  bool selects_episodes() const;
  /// The metadata conditions (not min_score, not distinct_sources).
  bool passes(const Episode& e) const;
  /// Throws Error naming `what` (e.g. "--since") unless since and until are
  /// ISO 8601 UTC times or their prefixes, as episodes record them:
  /// "2026", "2026-12", "2026-12-16", "2026-12-16T10", ... up to
  /// "2026-12-16T10:00:00Z". A time in another form would compare as text
  /// and silently keep the wrong episodes.
  void check_times(const std::string& since_what = "since", const std::string& until_what = "until") const;
};

/// True when `text` is a prefix of the form "YYYY-MM-DDTHH:MM:SSZ" with
/// digits where the form has them (at least the year).
bool is_iso_time_prefix(const std::string& text);

struct SearcherOptions {
  Metric metric = Metric::kCosine;
  PcaSpec pca;
  /// "exact", "ivf", "hnsw" or "auto" (resolve_index_kind on the snapshot).
  std::string index = "exact";
  /// IVF cells visited per query (0 = the index's default).
  int64_t nprobe = 0;
};

/// One ranked match of a search.
struct Hit {
  int64_t id = 0;
  float score = 0;                   ///< cosine similarity or Euclidean distance
  const Episode* episode = nullptr;  ///< in the searcher's snapshot (valid while it lives)
};

class Searcher {
 public:
  /// Wraps `index`, built over `snapshot`'s rows after `pca`.
  Searcher(std::shared_ptr<const MemorySnapshot> snapshot, SearcherOptions options, std::optional<Pca> pca,
           std::unique_ptr<LatentIndex> index);
  /// Builds options.index (resolved) over the snapshot's rows after `pca`.
  /// An HNSW build of many episodes shows a progress bar on stderr.
  static std::unique_ptr<Searcher> build(std::shared_ptr<const MemorySnapshot> snapshot,
                                         const SearcherOptions& options, std::optional<Pca> pca);

  /// q: [n, latent_dim] row-major → per query the best allowed matches after
  /// skipping `offset` of them, at most `top`, best first. top >= 1.
  std::vector<std::vector<Hit>> search(const float* q, int64_t n, int64_t top, const RecallFilter& filter,
                                       int64_t offset = 0) const;

  const MemorySnapshot& snapshot() const { return *snapshot_; }
  const std::shared_ptr<const MemorySnapshot>& snapshot_ptr() const { return snapshot_; }
  const SearcherOptions& options() const { return options_; }
  /// The resolved index kind: "exact", "ivf" or "hnsw".
  std::string kind() const { return index_->kind(); }
  const std::optional<Pca>& pca() const { return pca_; }
  const LatentIndex& index() const { return *index_; }
  /// Bytes held by the index in its stored form (LatentIndex::memory_bytes;
  /// the snapshot not counted).
  int64_t bytes() const;

  /// Consumes the searcher and hands back its index (to bring an HNSW graph
  /// up to date for the next snapshot instead of rebuilding it).
  std::unique_ptr<LatentIndex> take_index() && { return std::move(index_); }

 private:
  /// The hits of one query `q` (in the index's space) scored again from the
  /// snapshot's exact latents, and ranked by those scores: for an index that
  /// scores rounded vectors (LatentIndex::rounded_scores), so that a recall
  /// reports the same scores, whichever index found its hits.
  void rescore(const float* q, SearchResult& r) const;

  std::shared_ptr<const MemorySnapshot> snapshot_;
  SearcherOptions options_;
  std::optional<Pca> pca_;
  std::unique_ptr<LatentIndex> index_;
};

/// Where a memory keeps its index files, and whether they may be written.
struct IndexFiles {
  /// IVF: `<ivf_folder>/ivf-<metric>-<pca>-<stamp>.faiss` ("" = not kept).
  std::filesystem::path ivf_folder;
  /// HNSW without PCA: `<hnsw_folder>/hnsw-<metric>-none-rev<seq>.hnsw` (+ .json)
  /// ("" = not kept).
  std::filesystem::path hnsw_folder;
  /// Write what was built or brought up to date (a failure to write only
  /// costs a rebuild next time).
  bool save = false;
  /// The store's change log (MemoryStore::changes_since), to bring a saved
  /// or previous HNSW graph up to date; empty = always rebuild.
  std::function<MemoryChanges(int64_t after)> changes_since;
  /// The files of `store` (index_folder, index_cache_folder), its change log
  /// read through `store`, saving when `writable`.
  static IndexFiles of(MemoryStore& store, bool writable);
};

/// The searcher for `snapshot`: an IVF index read from its file when one was
/// saved for this content; an HNSW graph (no PCA) taken from `previous` or
/// the newest saved one and brought up to date from the change log (a graph
/// that is damaged, of another memory, or whose log does not reach back is
/// rebuilt, never searched); otherwise built. What was built is saved when
/// files.save.
std::unique_ptr<Searcher> open_searcher(std::shared_ptr<const MemorySnapshot> snapshot,
                                        const SearcherOptions& options, std::optional<Pca> pca,
                                        const IndexFiles& files,
                                        std::unique_ptr<Searcher> previous = nullptr);

/// The folder where a memory's approximate indexes are kept: "<db>.index".
std::filesystem::path index_folder(const std::filesystem::path& db);
/// Where the HNSW graph of `store` is kept: index_folder() for a file; for a
/// PostgreSQL memory a folder of the user's cache (empty when neither
/// XDG_CACHE_HOME nor HOME is set: kept in memory only).
std::filesystem::path index_cache_folder(const MemoryStore& store);

}  // namespace episodic

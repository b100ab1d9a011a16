// episodic/memory/latent_index.h — nearest-neighbour search over latents.
//
// Usage:
//   auto index = episodic::make_index("exact", 2000, episodic::Metric::kCosine);
//   index->add(x.data(), ids.data(), n);           // x: [n, 2000] row-major
//   episodic::SearchResult r = index->search(q.data(), nq, 3);
//   r.id(0, 0), r.score(0, 0)                      // best match of query 0
//
// The contract (faiss-style): dim(), size(), train() where needed, add() with
// caller-chosen int64 ids, search() → for each query its k best ids and
// scores, best first, padded with id -1 when the index holds fewer than k.
//
// Scores: Metric::kCosine gives cosine similarity (higher is better; vectors
// and queries are L2-normalised inside, a zero vector stays zero and scores
// 0); Metric::kEuclidean gives the Euclidean distance (lower is better, not
// squared). Padding entries have score -inf (cosine) or +inf (Euclidean).
//
// Kinds:
// * "exact"  ExactIndex: all vectors in one contiguous matrix; a search is one
//   matrix product for the whole query batch (the system BLAS sgemm for 8 or
//   more queries, streaming dot products for fewer, OpenMP threads),
//   followed by a top-k selection per query.
// * "ivf"    IvfIndex: FAISS IndexIVFFlat (inverted lists over k-means
//   cells). Approximate: it searches `nprobe` of `nlist` cells. Needs train()
//   (or is trained by its first add()). save()/load() use FAISS's own file
//   format; a memory keeps it beside its database (docs/memory-schema.md).
// * "faiss-flat"  FaissFlatIndex: FAISS IndexFlatIP / IndexFlatL2, exact; the
//   peer the benchmark compares with.
// * "hnsw"   HnswIndex: hnswlib's hierarchical navigable small-world graph.
//   Approximate: a query walks the graph keeping the `ef_search` best
//   candidates (more = slower, closer to exact). Cosine is the inner product
//   of normalised vectors. Episodes can be removed (marked deleted, skipped
//   by searches) and added at any time, so a memory updates its index from the
//   change log instead of rebuilding it. save()/load() as for "ivf".
//
// Filtered search (search_filtered): only the ids an IdFilter allows are
// returned, still the k best of them, padded as above. Where the filter acts:
// * exact: inside the scan (rows the filter rejects are never ranked), so it
//   is the exact top-k of the allowed rows;
// * ivf: inside the scan of the visited cells, which holds only allowed
//   rows. When the filter lists the rows it allows (IdFilter::allowed_ids),
//   the search is exact over them, and costs what IVF's visit does where
//   the bound below prunes:
//   - first nprobe / p cells (p: the share of rows allowed; capped at
//     nlist), so that they hold as many allowed rows as an unfiltered
//     search sees, of the cells that hold allowed rows only (counted per
//     cell once per search), nearest the query first;
//   - then every further cell holding allowed rows that could still hold a
//     better one than the k-th found, by |q - x| >= |q - c| - r for the
//     members x of the cell of centroid c and radius r (the radii are kept
//     per cell, recomputed after the cells change). A query the filter
//     cuts off from its own region, whose best allowed rows lie away from
//     it where the order of the centroids says little, is thus not left
//     with IVF's guess: its recall is the exact scan's. In high dimensions
//     the bound prunes little, so a filter keeping half the rows costs
//     about an exact scan (docs/index.md, "Filtered recall").
//   A cell is scanned as one [rows, d] block when most of its rows are
//   allowed, row by row otherwise. Without the list, FAISS's IDSelector
//   filters inside its own scan, and a query whose visited cells hold
//   fewer than k allowed rows visits 4x the cells again, up to every cell
//   (IVF's usual approximation over the allowed rows);
// * hnsw: Debian's hnswlib 0.6.2 has no filter hook (BaseFilterFunctor came
//   with 0.7), and a graph walk that only drops rejected nodes at the end
//   loses recall exactly when the filter is selective (the walk's ef best
//   candidates may hold none of the allowed rows). So a planner picks, per
//   query, the cheaper of two searches that cannot lose recall to the
//   filter:
//   - an exact scan of just the allowed rows (their vectors are read from
//     the graph's own storage, deleted slots skipped), when their count A is
//     at most kHnswExactScanFactor x the graph's expected work
//     (max(ef_search, wide) candidates); it is exact, and for a selective
//     filter also the faster (docs/index.md, "Filtered recall");
//   - otherwise the graph, asked for wide = max(4k / p, 64) candidates
//     (ef widened to that) of which the rejected ones are dropped; a query
//     that still finds fewer than k allowed, or whose candidates hold under
//     kHnswCutOffShare x p allowed ones (a filter correlated with the
//     query: it cuts the query off from its neighbourhood, and the allowed
//     rows found are the nearest of a few at its edge, not the best), is
//     asked again with 4x wide, and falls to the exact scan once that would
//     cost less. A non-selective
//     filter thus costs about what an unfiltered search does, a selective
//     one about A distances, and either keeps HNSW's unfiltered recall.
//   Without IdFilter::allowed_ids the allowed rows are counted by walking
//   the graph's labels once per search() call.
// * faiss-flat: the graph-free default of the interface: searched for more
//   candidates (4k, at least 64, growing 4x up to every vector) and the
//   rejected ones dropped.
//
// Thread-safety: search() is const and may run concurrently with other
// search() calls; add()/train() need exclusive access.
#pragma once

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "util/memory_tuning.h"

namespace episodic {

enum class Metric { kCosine, kEuclidean };

/// "cosine" / "euclidean" ↔ Metric. Throws Error for another name.
Metric metric_from_string(const std::string& name);
std::string to_string(Metric m);

/// Results of a batch of `n` queries with `k` answers each.
struct SearchResult {
  int64_t n = 0, k = 0;
  std::vector<float> scores;  ///< [n, k], best first
  std::vector<int64_t> ids;   ///< [n, k], -1 where fewer than k were found
  float score(int64_t q, int64_t j) const { return scores[static_cast<size_t>(q * k + j)]; }
  int64_t id(int64_t q, int64_t j) const { return ids[static_cast<size_t>(q * k + j)]; }
};

/// Which ids a filtered search may return. allows() is called from the
/// search's threads at once: it must be safe to call concurrently and give
/// the same answer for the same id during one search.
class IdFilter {
 public:
  virtual ~IdFilter() = default;
  virtual bool allows(int64_t id) const = 0;
  /// Every id allows() accepts, ascending, when the filter knows them
  /// (the recall engine's filter does); nullptr when it does not. An index
  /// uses the list to plan the search (how selective the filter is, and
  /// which rows an exact scan of the allowed rows reads).
  virtual const std::vector<int64_t>* allowed_ids() const { return nullptr; }
};

/// HNSW's planner (above): an exact scan of the A allowed rows is chosen
/// while A <= this x the candidates the graph would keep. A graph search
/// computes a distance for each neighbour of each expanded candidate (up to
/// 2m = 32 on the bottom layer), so about 32 distances per candidate kept;
/// a scan computes A, and streams them without the graph's random reads.
constexpr int64_t kHnswExactScanFactor = 32;
/// HNSW's planner (above): a graph search's candidates holding fewer allowed
/// rows than this x the filter's share p are a neighbourhood the filter
/// cuts the query off from, and the search is asked wider. An unrelated
/// filter keeps about p of any neighbourhood: the first search's
/// max(64, 4k / p) candidates hold p of that, at least 4k allowed rows on
/// average, and falling to half of it is a shortfall chance rarely gives.
constexpr double kHnswCutOffShare = 0.5;

class LatentIndex {
 public:
  virtual ~LatentIndex() = default;
  virtual int64_t dim() const = 0;
  virtual int64_t size() const = 0;
  virtual Metric metric() const = 0;
  /// "exact", "ivf", "faiss-flat", "hnsw".
  virtual std::string kind() const = 0;
  /// Learns what the index needs from sample vectors x: [n, dim]. No-op for
  /// exact indexes.
  virtual void train(const float* x, int64_t n) {
    (void)x;
    (void)n;
  }
  virtual bool is_trained() const { return true; }
  /// x: [n, dim] row-major; ids: [n] caller-chosen ids (not checked unique).
  virtual void add(const float* x, const int64_t* ids, int64_t n) = 0;
  /// q: [n, dim] row-major → [n, k]. k >= 1.
  virtual SearchResult search(const float* q, int64_t n, int64_t k) const = 0;
  /// As search(), returning only ids `filter` allows (see above for where
  /// each kind applies it). The default searches for more and drops.
  virtual SearchResult search_filtered(const float* q, int64_t n, int64_t k, const IdFilter& filter) const;
  /// True when the scores come from rounded copies of the vectors (HNSW's
  /// half and 8-bit storage): whoever holds the exact vectors re-scores the hits
  /// (the searcher does).
  virtual bool rounded_scores() const { return false; }
  /// How many hits to ask for when the caller re-scores them from the exact
  /// vectors and keeps the best k: more than k where the rounding is coarse
  /// enough to push a true top-k hit just below the k-th (8-bit codes).
  virtual int64_t candidates(int64_t k) const { return k; }
  /// Bytes the index holds: its vectors (in their stored form), ids and
  /// links. The default counts 4-byte components and an 8-byte id a vector.
  virtual int64_t memory_bytes() const { return size() * (dim() * 4 + 8); }
};

class ExactIndex final : public LatentIndex {
 public:
  ExactIndex(int64_t dim, Metric metric);
  int64_t dim() const override { return dim_; }
  int64_t size() const override { return static_cast<int64_t>(ids_.size()); }
  Metric metric() const override { return metric_; }
  std::string kind() const override { return "exact"; }
  /// Pre-allocates room for n vectors (optional).
  void reserve(int64_t n);
  void add(const float* x, const int64_t* ids, int64_t n) override;
  SearchResult search(const float* q, int64_t n, int64_t k) const override;
  /// Rejected rows are skipped inside the scan.
  SearchResult search_filtered(const float* q, int64_t n, int64_t k, const IdFilter& filter) const override;

 private:
  int64_t dim_;
  Metric metric_;
  // On 2 MiB pages (util/memory_tuning.h): a query streams all of it.
  std::vector<float, HugePageAllocator<float>> data_;  ///< [size, dim], normalised for cosine
  std::vector<float> norms2_;                          ///< [size] squared norms (Euclidean)
  std::vector<int64_t> ids_;
};

struct IvfOptions {
  /// Number of k-means cells; 0 = sqrt(n) of the first training set,
  /// clamped to [1, n/39] (FAISS wants ~39 training points per cell).
  int64_t nlist = 0;
  /// Cells visited per query; 0 = max(1, nlist/10). More = slower, closer to
  /// exact; nprobe = nlist is exact.
  int64_t nprobe = 0;
  /// k-means iterations when training.
  int niter = 10;
  /// Training sample cap (rows), to bound the k-means cost.
  int64_t max_train = 30000;
};

class IvfIndex final : public LatentIndex {
 public:
  IvfIndex(int64_t dim, Metric metric, IvfOptions options = {});
  ~IvfIndex() override;
  int64_t dim() const override { return dim_; }
  int64_t size() const override;
  Metric metric() const override { return metric_; }
  std::string kind() const override { return "ivf"; }
  void train(const float* x, int64_t n) override;
  bool is_trained() const override;
  /// Trains on x first when not trained yet.
  void add(const float* x, const int64_t* ids, int64_t n) override;
  SearchResult search(const float* q, int64_t n, int64_t k) const override;
  /// The filter is FAISS's IDSelector for this search.
  SearchResult search_filtered(const float* q, int64_t n, int64_t k, const IdFilter& filter) const override;

  int64_t nlist() const;
  int64_t nprobe() const;
  void set_nprobe(int64_t nprobe);

  /// Writes the index atomically (FAISS format). Throws Error naming the file.
  void save(const std::filesystem::path& path) const;
  /// Reads an index saved by save(); throws Error naming the file when it is
  /// missing, corrupt, or of another dimension/metric than asked for.
  static std::unique_ptr<IvfIndex> load(const std::filesystem::path& path, int64_t dim, Metric metric);

 private:
  struct Impl;
  int64_t dim_;
  Metric metric_;
  IvfOptions options_;
  std::unique_ptr<Impl> impl_;
};

class FaissFlatIndex final : public LatentIndex {
 public:
  FaissFlatIndex(int64_t dim, Metric metric);
  ~FaissFlatIndex() override;
  int64_t dim() const override { return dim_; }
  int64_t size() const override;
  Metric metric() const override { return metric_; }
  std::string kind() const override { return "faiss-flat"; }
  void add(const float* x, const int64_t* ids, int64_t n) override;
  SearchResult search(const float* q, int64_t n, int64_t k) const override;

 private:
  struct Impl;
  int64_t dim_;
  Metric metric_;
  std::unique_ptr<Impl> impl_;
};

struct HnswOptions {
  /// Graph degree (links per node and layer; twice that on the bottom layer).
  int64_t m = 16;
  /// Candidates kept while inserting: higher builds a better graph, slower.
  int64_t ef_construction = 200;
  /// Candidates kept while searching (at least k is used). 512 keeps
  /// recall@1 near 1 at 1e6 latents of the paper's 2000-d, where 128 and 256
  /// lose first matches (docs/index.md has the measurements).
  int64_t ef_search = 512;
  /// Seed of the level generator.
  uint64_t seed = 100;
  /// How the graph stores its vectors. Every distance an insert computes
  /// waits on the lines of the other vector, so fewer bytes build faster
  /// (docs/index.md, "Half storage" and "8-bit codes", for the figures at
  /// 1e6 x 384-d).
  /// - kInt8 (the default): each vector (normalised for cosine) scaled by
  ///   127 / its largest component and rounded, with that step and its
  ///   squared norm: dim + 8 bytes. Each component is within half a step of
  ///   itself, so a score is within sqrt(dim) / 2 (step_q + step_x +
  ///   step_q step_x sqrt(dim) / 2) of the exact one, and vectors closer
  ///   than that may swap: a caller holding the exact vectors asks for
  ///   candidates(k) hits and ranks them again (the searcher does). Built in
  ///   0.63x float32's time, 0.36x its memory, recall@1 0.998 after the
  ///   re-rank against 0.999. A component that is not finite is refused.
  /// - kFloat16: IEEE half, round to nearest even, the query rounded the
  ///   same way: a score within 2 * 2^-11 of the exact cosine (2^-11 (|q| +
  ///   |x|) of a distance). A component beyond 65504 is refused (Error).
  ///   0.79x float32's build time, 0.56x its memory, recall@1 0.997.
  /// - kFloat32: the vectors as given.
  /// A saved graph keeps its storage.
  enum class Storage { kFloat32, kFloat16, kInt8 };
  Storage storage = Storage::kInt8;
};

/// Hits an 8-bit graph hands a re-ranking caller, at least (2k when more).
inline constexpr size_t kHnswRerankCandidates = 32;

/// "float32" / "float16" / "int8"; Error naming the choices for another.
const char* to_string(HnswOptions::Storage s);
HnswOptions::Storage hnsw_storage_from_string(const std::string& s);

namespace detail {
/// The kernels of half storage this CPU runs ("avx512f", "avx2", "scalar"),
/// and one of them by name: the dot product (`ip`) or the squared distance
/// of two half vectors of n components. For tests.
std::vector<std::string> hnsw_half_kernels();
float hnsw_half_kernel(const std::string& name, bool ip, const uint16_t* a, const uint16_t* b, size_t n);
/// A float rounded to half (nearest even), as the index stores it.
uint16_t hnsw_to_half(float x);
/// The kernels of 8-bit storage this CPU runs ("avx512bw", "avx2",
/// "scalar"), and one by name: the integer dot product of n codes.
std::vector<std::string> hnsw_int8_kernels();
int32_t hnsw_int8_kernel(const std::string& name, const int8_t* a, const int8_t* b, size_t n);
}  // namespace detail

class HnswIndex final : public LatentIndex {
 public:
  HnswIndex(int64_t dim, Metric metric, HnswOptions options = {});
  ~HnswIndex() override;
  int64_t dim() const override { return dim_; }
  /// Live vectors (added and not removed).
  int64_t size() const override;
  Metric metric() const override { return metric_; }
  std::string kind() const override { return "hnsw"; }
  /// Makes room for n vectors in all (optional): a graph added to in
  /// batches otherwise grows by doubling, copying itself each time.
  void reserve(int64_t n);
  /// Inserts in parallel (OpenMP threads). An id already in the index has its
  /// vector replaced (and is live again if it was removed).
  void add(const float* x, const int64_t* ids, int64_t n) override;
  /// Batches run one query per thread (OpenMP).
  SearchResult search(const float* q, int64_t n, int64_t k) const override;
  /// The planner above: an exact scan of the allowed rows or the graph with
  /// a widened ef, per query.
  SearchResult search_filtered(const float* q, int64_t n, int64_t k, const IdFilter& filter) const override;
  bool rounded_scores() const override { return options_.storage != HnswOptions::Storage::kFloat32; }
  int64_t candidates(int64_t k) const override {
    return options_.storage == HnswOptions::Storage::kInt8
               ? std::max<int64_t>(2 * k, static_cast<int64_t>(kHnswRerankCandidates))
               : k;
  }

  /// The graph's allocation: every reserved node (stored vector, layer-0
  /// links, id), the upper layers' links and the id map.
  int64_t memory_bytes() const override;

  /// Marks the ids deleted: searches skip them; their slots stay allocated
  /// until the index is rebuilt (deleted()). Returns how many were live.
  int64_t remove(const int64_t* ids, int64_t n);
  /// Removed vectors still holding memory.
  int64_t deleted() const;
  bool contains(int64_t id) const;
  int64_t ef_search() const { return options_.ef_search; }
  void set_ef_search(int64_t ef);
  const HnswOptions& options() const { return options_; }

  /// Writes the index atomically (hnswlib's format) and, beside it,
  /// `<path>.json` with dimension, metric, size and a checksum of the file.
  /// Throws Error naming the file.
  void save(const std::filesystem::path& path) const;
  /// Reads an index saved by save(), after checking the checksum: Error
  /// naming the file when either file is missing, corrupt, or of another
  /// dimension/metric than asked for (a damaged graph is never searched).
  static std::unique_ptr<HnswIndex> load(const std::filesystem::path& path, int64_t dim, Metric metric);

 private:
  struct Impl;
  int64_t dim_;
  Metric metric_;
  HnswOptions options_;
  std::unique_ptr<Impl> impl_;
};

/// "exact", "ivf", "faiss-flat" or "hnsw". Throws Error listing the kinds for another.
std::unique_ptr<LatentIndex> make_index(const std::string& kind, int64_t dim, Metric metric);

/// L2-normalises each row of x ([n, dim]) in place; zero rows stay zero.
void normalize_rows(float* x, int64_t n, int64_t dim);

}  // namespace episodic

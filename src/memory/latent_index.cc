#include "memory/latent_index.h"

#include <Eigen/Dense>
#include <cblas.h>
#include <faiss/IndexFlat.h>
#include <faiss/IndexIVFFlat.h>
#include <faiss/impl/FaissException.h>
#include <faiss/index_io.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <mutex>
#include <queue>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace {

using MatF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
constexpr int64_t kChunkRows = 4096;

// out[r] = q · x_r for `rows` rows of x (row-major, d columns). Four rows at
// a time, each its own vector accumulator and all sharing the loads of q, so
// the loop does not wait on one chain of additions. The four rows lie a
// quarter of the block apart: four streams at once keep more reads in
// flight than one (at 384-d one stream per core reached about 46 GB/s
// against a measured 68). Compiled for AVX-512, AVX2 + FMA and the baseline,
// chosen when the program starts (the build itself is portable).
__attribute__((target_clones("avx512f", "arch=haswell", "default"))) void dot_rows(const float* q,
                                                                                   const float* x,
                                                                                   int64_t rows, int64_t d,
                                                                                   float* out) {
  const int64_t quarter = rows / 4;
  for (int64_t r = 0; r < quarter; ++r) {
    const float *x0 = x + r * d, *x1 = x0 + quarter * d, *x2 = x1 + quarter * d, *x3 = x2 + quarter * d;
    float s0 = 0, s1 = 0, s2 = 0, s3 = 0;
#pragma omp simd reduction(+ : s0, s1, s2, s3)
    for (int64_t j = 0; j < d; ++j) {
      s0 += q[j] * x0[j];
      s1 += q[j] * x1[j];
      s2 += q[j] * x2[j];
      s3 += q[j] * x3[j];
    }
    out[r] = s0;
    out[r + quarter] = s1;
    out[r + 2 * quarter] = s2;
    out[r + 3 * quarter] = s3;
  }
  for (int64_t r = 4 * quarter; r < rows; ++r) {
    const float* xr = x + r * d;
    float s0 = 0;
#pragma omp simd reduction(+ : s0)
    for (int64_t j = 0; j < d; ++j) s0 += q[j] * xr[j];
    out[r] = s0;
  }
}

// Raw exhaustive search: for each query the k best database rows by inner
// product (ip = true, larger is better) or squared L2 (smaller is better).
// dist/labels: [nq, k]; labels are row positions, -1 padded. mask: [nb],
// rows with 0 are never ranked (nullptr: every row).
void gemm_topk(const float* xb, const float* norms2, int64_t nb, int64_t d, const float* q, int64_t nq,
               int64_t k, bool ip, float* dist, int64_t* labels, const char* mask = nullptr) {
  using Entry = std::pair<float, int64_t>;  // key (larger is better), position
  struct Worse {
    bool operator()(const Entry& a, const Entry& b) const { return a.first > b.first; }
  };
  using Heap = std::priority_queue<Entry, std::vector<Entry>, Worse>;  // top = worst kept
  const int64_t nchunks = (nb + kChunkRows - 1) / kChunkRows;
  Eigen::Map<const MatF> qm(q, nq, d);

  auto scan = [&](const MatF& s, int64_t r0, int64_t rn, int64_t i, Heap& h) {
    const float* si = s.data() + i * rn;
    for (int64_t j = 0; j < rn; ++j) {
      if (mask && !mask[r0 + j]) continue;
      // Key: larger is better. L2: 2 q.x - |x|^2 (= |q|^2 - d^2).
      const float key = ip ? si[j] : 2.0f * si[j] - norms2[r0 + j];
      if (static_cast<int64_t>(h.size()) < k) {
        h.emplace(key, r0 + j);
      } else if (key > h.top().first) {
        h.pop();
        h.emplace(key, r0 + j);
      }
    }
  };
  std::vector<std::vector<Heap>> heaps;
  if (nq >= 8) {
    // Batches: one large SGEMM per chunk through the system BLAS (OpenBLAS:
    // vectorised for the CPU it runs on, threaded), then the selection in
    // parallel over queries.
    heaps.assign(1, std::vector<Heap>(nq));
    constexpr int64_t kBatchChunk = 4 * kChunkRows;
    for (int64_t r0 = 0; r0 < nb; r0 += kBatchChunk) {
      const int64_t rn = std::min(kBatchChunk, nb - r0);
      MatF s(nq, rn);
      cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, static_cast<int>(nq), static_cast<int>(rn),
                  static_cast<int>(d), 1.0f, q, static_cast<int>(d), xb + r0 * d, static_cast<int>(d), 0.0f,
                  s.data(), static_cast<int>(rn));
#pragma omp parallel for schedule(static)
      for (int64_t i = 0; i < nq; ++i) scan(s, r0, rn, i, heaps[0][i]);
    }
  } else {
    // Few queries: memory-bound; each thread streams its own chunks of rows.
    const int nthreads = std::max(1, std::min<int>(omp_get_max_threads(), static_cast<int>(nchunks)));
    heaps.assign(static_cast<size_t>(nthreads), std::vector<Heap>(nq));
#pragma omp parallel for num_threads(nthreads) schedule(dynamic, 1)
    for (int64_t c = 0; c < nchunks; ++c) {
      const int64_t r0 = c * kChunkRows, rn = std::min(kChunkRows, nb - r0);
      MatF s(nq, rn);
      for (int64_t i = 0; i < nq; ++i) dot_rows(q + i * d, xb + r0 * d, rn, d, s.data() + i * rn);
      auto& mine = heaps[omp_get_thread_num()];
      for (int64_t i = 0; i < nq; ++i) scan(s, r0, rn, i, mine[i]);
    }
  }
  std::vector<Entry> all;
  for (int64_t i = 0; i < nq; ++i) {
    all.clear();
    for (auto& th : heaps)
      for (Heap& h = th[i]; !h.empty(); h.pop()) all.push_back(h.top());
    std::sort(all.begin(), all.end(), [](const Entry& a, const Entry& b) {
      return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    if (!ip) {
      // The expansion |q|²+|x|²-2q·x loses digits near 0: the kept candidates'
      // squared distances are recomputed directly (key = -d², best first).
      if (static_cast<int64_t>(all.size()) > k) all.resize(static_cast<size_t>(k));
      for (Entry& e : all)
        e.first = -(qm.row(i) - Eigen::Map<const Eigen::RowVectorXf>(xb + e.second * d, d)).squaredNorm();
      std::sort(all.begin(), all.end(), [](const Entry& a, const Entry& b) {
        return a.first != b.first ? a.first > b.first : a.second < b.second;
      });
    }
    for (int64_t j = 0; j < k; ++j) {
      if (j < static_cast<int64_t>(all.size())) {
        dist[i * k + j] = ip ? all[j].first : -all[j].first;
        labels[i * k + j] = all[j].second;
      } else {
        dist[i * k + j] = ip ? -std::numeric_limits<float>::infinity()
                             : std::numeric_limits<float>::infinity();
        labels[i * k + j] = -1;
      }
    }
  }
}

// FAISS flat index whose search is the GEMM above: FAISS's own exhaustive
// search runs on the reference BLAS here, which makes IVF training (k-means
// assignment) and adding slow. Stays an IndexFlat for FAISS's file format.
struct GemmFlatIP : faiss::IndexFlatIP {
  using faiss::IndexFlatIP::IndexFlatIP;
  void search(idx_t n, const float* x, idx_t k, float* distances, idx_t* labels,
              const faiss::SearchParameters* = nullptr) const override {
    gemm_topk(get_xb(), nullptr, ntotal, d, x, n, k, true, distances, labels);
  }
};
struct GemmFlatL2 : faiss::IndexFlatL2 {
  using faiss::IndexFlatL2::IndexFlatL2;
  mutable std::vector<float> norms2;
  void search(idx_t n, const float* x, idx_t k, float* distances, idx_t* labels,
              const faiss::SearchParameters* = nullptr) const override {
    if (static_cast<idx_t>(norms2.size()) != ntotal) {
      norms2.resize(static_cast<size_t>(ntotal));
      Eigen::Map<const MatF> xm(get_xb(), ntotal, d);
      for (idx_t i = 0; i < ntotal; ++i) norms2[i] = xm.row(i).squaredNorm();
    }
    gemm_topk(get_xb(), norms2.data(), ntotal, d, x, n, k, false, distances, labels);
  }
};

std::vector<float> prepared(const float* x, int64_t n, int64_t d, Metric m) {
  std::vector<float> v(x, x + n * d);
  if (m == Metric::kCosine) normalize_rows(v.data(), n, d);
  return v;
}

// FAISS distances → our scores (cosine similarity / Euclidean distance).
SearchResult from_faiss(int64_t n, int64_t k, Metric m, const std::vector<float>& dist,
                        std::vector<int64_t> ids) {
  SearchResult r;
  r.n = n;
  r.k = k;
  r.scores.resize(dist.size());
  for (size_t i = 0; i < dist.size(); ++i) {
    if (ids[i] < 0) {
      r.scores[i] = m == Metric::kCosine ? -std::numeric_limits<float>::infinity()
                                         : std::numeric_limits<float>::infinity();
    } else {
      r.scores[i] = m == Metric::kCosine ? dist[i] : std::sqrt(std::max(0.0f, dist[i]));
    }
  }
  r.ids = std::move(ids);
  return r;
}

void check_k(int64_t k) {
  if (k < 1) throw Error("search: k must be >= 1, got " + std::to_string(k));
}

}  // namespace

Metric metric_from_string(const std::string& name) {
  if (name == "cosine") return Metric::kCosine;
  if (name == "euclidean") return Metric::kEuclidean;
  throw Error("unknown metric '" + name + "', expected cosine or euclidean");
}

SearchResult LatentIndex::search_filtered(const float* q, int64_t n, int64_t k,
                                          const IdFilter& filter) const {
  check_k(k);
  const int64_t total = size();
  SearchResult out;
  out.n = n;
  out.k = k;
  const float pad = metric() == Metric::kCosine ? -std::numeric_limits<float>::infinity()
                                                : std::numeric_limits<float>::infinity();
  out.scores.assign(static_cast<size_t>(n * k), pad);
  out.ids.assign(static_cast<size_t>(n * k), -1);
  // Each query searched for more until k of its answers are allowed or the
  // whole index was asked for.
  std::vector<int64_t> todo(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) todo[static_cast<size_t>(i)] = i;
  int64_t wide = std::min(total, std::max<int64_t>(4 * k, 64));
  while (!todo.empty() && wide > 0) {
    std::vector<float> qs;
    for (int64_t i : todo) qs.insert(qs.end(), q + i * dim(), q + (i + 1) * dim());
    const SearchResult r = search(qs.data(), static_cast<int64_t>(todo.size()), wide);
    std::vector<int64_t> again;
    for (size_t t = 0; t < todo.size(); ++t) {
      const int64_t i = todo[t];
      int64_t got = 0;
      for (int64_t j = 0; j < wide && got < k; ++j) {
        const int64_t id = r.id(static_cast<int64_t>(t), j);
        if (id < 0) break;
        if (!filter.allows(id)) continue;
        out.ids[static_cast<size_t>(i * k + got)] = id;
        out.scores[static_cast<size_t>(i * k + got)] = r.score(static_cast<int64_t>(t), j);
        ++got;
      }
      if (got < k && wide < total) again.push_back(i);
    }
    todo = std::move(again);
    wide = std::min(total, wide * 4);
  }
  return out;
}

std::string to_string(Metric m) { return m == Metric::kCosine ? "cosine" : "euclidean"; }

void normalize_rows(float* x, int64_t n, int64_t dim) {
  for (int64_t i = 0; i < n; ++i) {
    Eigen::Map<Eigen::RowVectorXf> r(x + i * dim, dim);
    const float nrm = r.norm();
    if (nrm > 0) r /= nrm;
  }
}

// ---------------------------------------------------------------- ExactIndex

ExactIndex::ExactIndex(int64_t dim, Metric metric) : dim_(dim), metric_(metric) {
  EPISODIC_CHECK(dim >= 1, "index dimension " << dim);
}

void ExactIndex::reserve(int64_t n) {
  data_.reserve(static_cast<size_t>(n * dim_));
  ids_.reserve(static_cast<size_t>(n));
  if (metric_ == Metric::kEuclidean) norms2_.reserve(static_cast<size_t>(n));
}

void ExactIndex::add(const float* x, const int64_t* ids, int64_t n) {
  const size_t off = data_.size();
  data_.insert(data_.end(), x, x + n * dim_);
  if (metric_ == Metric::kCosine) {
    normalize_rows(data_.data() + off, n, dim_);
  } else {
    Eigen::Map<const MatF> xm(x, n, dim_);
    for (int64_t i = 0; i < n; ++i) norms2_.push_back(xm.row(i).squaredNorm());
  }
  ids_.insert(ids_.end(), ids, ids + n);
}

SearchResult ExactIndex::search(const float* q, int64_t n, int64_t k) const {
  check_k(k);
  std::vector<float> qv = prepared(q, n, dim_, metric_);
  std::vector<float> dist(static_cast<size_t>(n * k));
  std::vector<int64_t> pos(static_cast<size_t>(n * k));
  gemm_topk(data_.data(), norms2_.data(), size(), dim_, qv.data(), n, k, metric_ == Metric::kCosine,
            dist.data(), pos.data());
  for (auto& p : pos)
    if (p >= 0) p = ids_[static_cast<size_t>(p)];
  return from_faiss(n, k, metric_, dist, std::move(pos));
}

SearchResult ExactIndex::search_filtered(const float* q, int64_t n, int64_t k, const IdFilter& filter) const {
  check_k(k);
  std::vector<char> mask(ids_.size());
  for (size_t r = 0; r < ids_.size(); ++r) mask[r] = filter.allows(ids_[r]) ? 1 : 0;
  std::vector<float> qv = prepared(q, n, dim_, metric_);
  std::vector<float> dist(static_cast<size_t>(n * k));
  std::vector<int64_t> pos(static_cast<size_t>(n * k));
  gemm_topk(data_.data(), norms2_.data(), size(), dim_, qv.data(), n, k, metric_ == Metric::kCosine,
            dist.data(), pos.data(), mask.data());
  for (auto& p : pos)
    if (p >= 0) p = ids_[static_cast<size_t>(p)];
  return from_faiss(n, k, metric_, dist, std::move(pos));
}

// ------------------------------------------------------------------ IvfIndex

struct IvfIndex::Impl {
  std::unique_ptr<faiss::Index> quantizer;
  std::unique_ptr<faiss::IndexIVFFlat> ivf;

  // Per cell: the largest distance of a member from its centroid, and the
  // centroid's squared norm; computed on the first filtered search after
  // the contents change (a removal leaves them a valid upper bound).
  struct CellBounds {
    std::vector<float> radius, centroid_norm2;
  };
  mutable std::mutex bounds_mu;
  mutable std::shared_ptr<const CellBounds> bounds;
  mutable int64_t bounds_ntotal = -1;

  std::shared_ptr<const CellBounds> cell_bounds() const {
    std::lock_guard<std::mutex> lk(bounds_mu);
    if (bounds && bounds_ntotal == static_cast<int64_t>(ivf->ntotal)) return bounds;
    auto b = std::make_shared<CellBounds>();
    const size_t cells = ivf->nlist, d = static_cast<size_t>(ivf->d);
    b->radius.assign(cells, 0.0f);
    b->centroid_norm2.assign(cells, 0.0f);
    Eigen::RowVectorXf c(static_cast<Eigen::Index>(d));
    for (size_t l = 0; l < cells; ++l) {
      ivf->quantizer->reconstruct(static_cast<faiss::Index::idx_t>(l), c.data());
      b->centroid_norm2[l] = c.squaredNorm();
      const size_t len = ivf->invlists->list_size(l);
      if (len == 0) continue;
      faiss::InvertedLists::ScopedCodes codes(ivf->invlists, l);
      Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> x(
          reinterpret_cast<const float*>(codes.get()), static_cast<Eigen::Index>(len),
          static_cast<Eigen::Index>(d));
      // Widened by float rounding's share, so that it stays an upper bound.
      b->radius[l] = std::sqrt((x.rowwise() - c).rowwise().squaredNorm().maxCoeff()) * (1.0f + 1e-5f);
    }
    bounds = std::move(b);
    bounds_ntotal = static_cast<int64_t>(ivf->ntotal);
    return bounds;
  }
};

IvfIndex::IvfIndex(int64_t dim, Metric metric, IvfOptions options)
    : dim_(dim), metric_(metric), options_(options), impl_(std::make_unique<Impl>()) {
  EPISODIC_CHECK(dim >= 1, "index dimension " << dim);
}
IvfIndex::~IvfIndex() = default;

int64_t IvfIndex::size() const { return impl_->ivf ? impl_->ivf->ntotal : 0; }
bool IvfIndex::is_trained() const { return impl_->ivf && impl_->ivf->is_trained; }
int64_t IvfIndex::nlist() const { return impl_->ivf ? static_cast<int64_t>(impl_->ivf->nlist) : 0; }
int64_t IvfIndex::nprobe() const { return impl_->ivf ? static_cast<int64_t>(impl_->ivf->nprobe) : 0; }
void IvfIndex::set_nprobe(int64_t nprobe) {
  options_.nprobe = nprobe;
  if (impl_->ivf) impl_->ivf->nprobe = static_cast<size_t>(std::clamp<int64_t>(nprobe, 1, nlist()));
}

void IvfIndex::train(const float* x, int64_t n) {
  if (n < 1) throw Error("ivf index: cannot train on 0 vectors");
  int64_t nlist = options_.nlist;
  if (nlist <= 0)
    nlist = std::clamp<int64_t>(static_cast<int64_t>(std::sqrt(static_cast<double>(n))), 1,
                                std::max<int64_t>(1, n / 39));
  nlist = std::min(nlist, n);
  const bool ip = metric_ == Metric::kCosine;
  if (ip) impl_->quantizer = std::make_unique<GemmFlatIP>(dim_);
  else impl_->quantizer = std::make_unique<GemmFlatL2>(dim_);
  impl_->ivf = std::make_unique<faiss::IndexIVFFlat>(impl_->quantizer.get(), dim_, static_cast<size_t>(nlist),
                                                     ip ? faiss::METRIC_INNER_PRODUCT : faiss::METRIC_L2);
  impl_->ivf->cp.niter = options_.niter;
  impl_->ivf->cp.verbose = false;
  // Evenly spaced subsample (deterministic) when n exceeds the cap.
  const int64_t m = std::min(n, std::max<int64_t>(options_.max_train, nlist));
  std::vector<float> sample;
  sample.reserve(static_cast<size_t>(m * dim_));
  for (int64_t i = 0; i < m; ++i) {
    const int64_t src = m == n ? i : i * n / m;
    sample.insert(sample.end(), x + src * dim_, x + (src + 1) * dim_);
  }
  if (ip) normalize_rows(sample.data(), m, dim_);
  impl_->ivf->cp.max_points_per_centroid = static_cast<int>(std::max<int64_t>(39, m / nlist + 1));
  try {
    impl_->ivf->train(m, sample.data());
  } catch (const faiss::FaissException& e) {
    throw Error(std::string("ivf index: training failed: ") + e.what());
  }
  set_nprobe(options_.nprobe > 0 ? options_.nprobe : std::max<int64_t>(1, nlist / 10));
}

void IvfIndex::add(const float* x, const int64_t* ids, int64_t n) {
  if (n == 0) return;
  if (!is_trained()) train(x, n);
  std::vector<float> v = prepared(x, n, dim_, metric_);
  impl_->ivf->add_with_ids(n, v.data(), ids);
}

SearchResult IvfIndex::search(const float* q, int64_t n, int64_t k) const {
  check_k(k);
  std::vector<float> dist(static_cast<size_t>(n * k));
  std::vector<int64_t> ids(static_cast<size_t>(n * k), -1);
  if (!impl_->ivf || size() == 0) {
    std::fill(dist.begin(), dist.end(), 0.0f);
    return from_faiss(n, k, metric_, dist, std::move(ids));
  }
  std::vector<float> qv = prepared(q, n, dim_, metric_);
  impl_->ivf->search(n, qv.data(), k, dist.data(), ids.data());
  return from_faiss(n, k, metric_, dist, std::move(ids));
}

namespace {

// The k best allowed rows of the IVF cells visited, scanned as dense
// [rows, d] blocks (an IVF-flat cell stores its vectors contiguously), in
// FAISS's distance convention (inner product, or squared L2).
class CellScan {
 public:
  CellScan(const faiss::InvertedLists* inv, int64_t d, bool ip, const float* q, int64_t k, const IdFilter& f)
      : inv_(inv), d_(d), ip_(ip), q_(q, d), k_(static_cast<size_t>(k)), filter_(f) {}

  /// Scans a cell holding `allowed` allowed rows: as one block when they
  /// are most of it, row by row (allowed ones only) when they are few.
  void visit(size_t cell, int64_t allowed) {
    ++visited;
    const size_t len = inv_->list_size(cell);
    if (len == 0) return;
    faiss::InvertedLists::ScopedCodes codes(inv_, cell);
    faiss::InvertedLists::ScopedIds ids(inv_, cell);
    Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> x(
        reinterpret_cast<const float*>(codes.get()), static_cast<Eigen::Index>(len), d_);
    const bool block = 4 * allowed >= static_cast<int64_t>(len);
    if (block)
      scores_ = ip_ ? Eigen::VectorXf(x * q_.transpose())
                    : Eigen::VectorXf((x.rowwise() - q_).rowwise().squaredNorm());
    for (size_t r = 0; r < len; ++r) {
      const int64_t id = ids.get()[r];
      float s;
      if (block) {
        s = scores_[static_cast<Eigen::Index>(r)];
        if (heap_.size() == k_ && !better(s, heap_.top().first)) continue;
        if (!filter_.allows(id)) continue;
      } else {
        if (!filter_.allows(id)) continue;
        const auto row = x.row(static_cast<Eigen::Index>(r));
        s = ip_ ? row.dot(q_) : (row - q_).squaredNorm();
        if (heap_.size() == k_ && !better(s, heap_.top().first)) continue;
      }
      heap_.emplace(s, id);
      if (heap_.size() > k_) heap_.pop();
    }
  }

  /// The k-th best row's distance between the prepared vectors; infinite
  /// while fewer than k were found.
  double kth_distance() const {
    if (heap_.size() < k_) return std::numeric_limits<double>::infinity();
    const double s = heap_.top().first;
    return std::sqrt(std::max(0.0, ip_ ? 2.0 - 2.0 * s : s));
  }

  /// Best first into dist[k] / ids[k], padded with id -1.
  void write(float* dist, int64_t* ids) {
    for (size_t j = heap_.size(); j < k_; ++j) ids[j] = -1;
    for (size_t j = heap_.size(); j-- > 0; heap_.pop()) {
      dist[j] = heap_.top().first;
      ids[j] = heap_.top().second;
    }
  }

  int64_t visited = 0;

 private:
  bool better(float a, float b) const { return ip_ ? a > b : a < b; }
  struct Worse {
    bool ip;
    bool operator()(const std::pair<float, int64_t>& a, const std::pair<float, int64_t>& b) const {
      return ip ? a.first > b.first : a.first < b.first;  // the worst kept on top
    }
  };

  const faiss::InvertedLists* inv_;
  int64_t d_;
  bool ip_;
  Eigen::Map<const Eigen::RowVectorXf> q_;
  size_t k_;
  const IdFilter& filter_;
  Eigen::VectorXf scores_;
  std::priority_queue<std::pair<float, int64_t>, std::vector<std::pair<float, int64_t>>, Worse> heap_{
      Worse{ip_}};
};

}  // namespace

SearchResult IvfIndex::search_filtered(const float* q, int64_t n, int64_t k, const IdFilter& filter) const {
  check_k(k);
  std::vector<float> dist(static_cast<size_t>(n * k));
  std::vector<int64_t> ids(static_cast<size_t>(n * k), -1);
  if (!impl_->ivf || size() == 0) {
    std::fill(dist.begin(), dist.end(), 0.0f);
    return from_faiss(n, k, metric_, dist, std::move(ids));
  }
  struct Selector final : faiss::IDSelector {
    const IdFilter* f;
    explicit Selector(const IdFilter* f) : f(f) {}
    bool is_member(idx_t id) const override { return f->allows(id); }
  } sel(&filter);
  faiss::SearchParametersIVF params;
  params.sel = &sel;
  std::vector<int64_t> todo(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) todo[static_cast<size_t>(i)] = i;
  std::vector<float> qv = prepared(q, n, dim_, metric_);
  if (const std::vector<int64_t>* allowed = filter.allowed_ids()) {
    // nprobe / p cells (p: the share of rows allowed), as many as needed for
    // the visited cells to hold as many allowed rows as an unfiltered search
    // sees; and of them only cells that hold allowed rows, nearest the query
    // first, so a filter that follows the clusters does not spend its visit
    // on cells without one allowed row. Then every further cell that could
    // hold a better allowed row than the k-th found, by the cell's radius.
    const auto* inv = impl_->ivf->invlists;
    const int64_t cells = nlist();
    std::vector<int64_t> allowed_in(static_cast<size_t>(cells), 0);
    for (int64_t c = 0; c < cells; ++c) {
      faiss::InvertedLists::ScopedIds list(inv, static_cast<size_t>(c));
      const size_t len = inv->list_size(static_cast<size_t>(c));
      for (size_t j = 0; j < len; ++j)
        allowed_in[static_cast<size_t>(c)] += filter.allows(list.get()[j]) ? 1 : 0;
    }
    const double p = static_cast<double>(allowed->size()) / static_cast<double>(size());
    const double visit = p > 0 ? std::ceil(static_cast<double>(nprobe()) / p) : static_cast<double>(cells);
    const bool ip = metric_ == Metric::kCosine;
    const auto bounds = impl_->cell_bounds();
    std::vector<float> cd(static_cast<size_t>(cells));
    std::vector<int64_t> ca(static_cast<size_t>(cells));
    for (int64_t i = 0; i < n; ++i) {
      const float* qi = qv.data() + i * dim_;
      impl_->ivf->quantizer->search(1, qi, cells, cd.data(), ca.data());
      CellScan scan(inv, dim_, ip, qi, k, filter);
      int64_t j = 0;
      double seen = 0;
      for (; j < cells && ca[j] >= 0; ++j) {
        const size_t c = static_cast<size_t>(ca[j]);
        if (allowed_in[c] == 0) continue;
        scan.visit(c, allowed_in[c]);
        seen += static_cast<double>(allowed_in[c]);
        if (seen >= static_cast<double>(k) && static_cast<double>(scan.visited) >= visit) break;
      }
      // |q - x| >= |q - c| - r for every member x of the cell of centroid c
      // and radius r (as distances between the prepared vectors).
      const double q2 = ip ? 1.0 : Eigen::Map<const Eigen::RowVectorXf>(qi, dim_).squaredNorm();
      for (++j; j < cells && ca[j] >= 0; ++j) {
        const size_t c = static_cast<size_t>(ca[j]);
        if (allowed_in[c] == 0) continue;
        const double to_c = std::sqrt(
            std::max(0.0, ip ? q2 + bounds->centroid_norm2[c] - 2.0 * cd[j] : cd[j]));
        if (to_c - bounds->radius[c] < scan.kth_distance()) scan.visit(c, allowed_in[c]);
      }
      scan.write(dist.data() + i * k, ids.data() + i * k);
    }
    return from_faiss(n, k, metric_, dist, std::move(ids));
  }
  // Without the allowed list: a query that found fewer than k allowed rows
  // visits 4x the cells again, up to all of them.
  const int64_t first = nprobe();
  for (int64_t probe = first;; probe = std::min(nlist(), probe * 4)) {
    params.nprobe = static_cast<size_t>(probe);
    std::vector<float> qs, d(todo.size() * static_cast<size_t>(k));
    std::vector<int64_t> l(todo.size() * static_cast<size_t>(k));
    for (int64_t i : todo) qs.insert(qs.end(), qv.begin() + i * dim_, qv.begin() + (i + 1) * dim_);
    impl_->ivf->search(static_cast<int64_t>(todo.size()), qs.data(), k, d.data(), l.data(), &params);
    std::vector<int64_t> again;
    for (size_t t = 0; t < todo.size(); ++t) {
      const size_t at = static_cast<size_t>(todo[t] * k);
      std::copy(d.begin() + t * k, d.begin() + (t + 1) * k, dist.begin() + at);
      std::copy(l.begin() + t * k, l.begin() + (t + 1) * k, ids.begin() + at);
      if (l[(t + 1) * k - 1] < 0) again.push_back(todo[t]);
    }
    todo = std::move(again);
    if (todo.empty() || probe >= nlist()) break;
  }
  return from_faiss(n, k, metric_, dist, std::move(ids));
}

void IvfIndex::save(const std::filesystem::path& path) const {
  EPISODIC_CHECK(impl_->ivf, "saving an untrained ivf index");
  write_atomic_with(path, [&](const std::filesystem::path& tmp) {
    try {
      faiss::write_index(impl_->ivf.get(), tmp.c_str());
    } catch (const faiss::FaissException& e) {
      throw Error("cannot write index '" + path.string() + "': " + e.what());
    }
  });
}

std::unique_ptr<IvfIndex> IvfIndex::load(const std::filesystem::path& path, int64_t dim, Metric metric) {
  std::unique_ptr<faiss::Index> raw;
  try {
    raw.reset(faiss::read_index(path.c_str()));
  } catch (const faiss::FaissException& e) {
    std::string what = e.what();
    throw Error("cannot read index '" + path.string() + "': " + what.substr(0, what.find('\n')));
  }
  auto* ivf = dynamic_cast<faiss::IndexIVFFlat*>(raw.get());
  if (ivf == nullptr) throw Error("index '" + path.string() + "' is not an IVF-flat index");
  const auto want = metric == Metric::kCosine ? faiss::METRIC_INNER_PRODUCT : faiss::METRIC_L2;
  if (ivf->d != dim || ivf->metric_type != want)
    throw Error("index '" + path.string() + "' has dimension " + std::to_string(ivf->d) +
                " and another metric or size than expected (dimension " + std::to_string(dim) + ", " +
                to_string(metric) + ")");
  auto out = std::make_unique<IvfIndex>(dim, metric);
  raw.release();
  out->impl_->ivf.reset(ivf);
  ivf->own_fields = false;
  out->impl_->quantizer.reset(ivf->quantizer);
  out->options_.nlist = static_cast<int64_t>(ivf->nlist);
  out->options_.nprobe = static_cast<int64_t>(ivf->nprobe);
  return out;
}

// ------------------------------------------------------------ FaissFlatIndex

struct FaissFlatIndex::Impl {
  std::unique_ptr<faiss::IndexFlat> flat;
  std::vector<int64_t> ids;
};

FaissFlatIndex::FaissFlatIndex(int64_t dim, Metric metric)
    : dim_(dim), metric_(metric), impl_(std::make_unique<Impl>()) {
  if (metric == Metric::kCosine) impl_->flat = std::make_unique<faiss::IndexFlatIP>(dim);
  else impl_->flat = std::make_unique<faiss::IndexFlatL2>(dim);
}
FaissFlatIndex::~FaissFlatIndex() = default;
int64_t FaissFlatIndex::size() const { return impl_->flat->ntotal; }

void FaissFlatIndex::add(const float* x, const int64_t* ids, int64_t n) {
  std::vector<float> v = prepared(x, n, dim_, metric_);
  impl_->flat->add(n, v.data());
  impl_->ids.insert(impl_->ids.end(), ids, ids + n);
}

SearchResult FaissFlatIndex::search(const float* q, int64_t n, int64_t k) const {
  check_k(k);
  std::vector<float> qv = prepared(q, n, dim_, metric_);
  std::vector<float> dist(static_cast<size_t>(n * k));
  std::vector<int64_t> pos(static_cast<size_t>(n * k));
  impl_->flat->search(n, qv.data(), k, dist.data(), pos.data());
  for (auto& p : pos)
    if (p >= 0) p = impl_->ids[static_cast<size_t>(p)];
  return from_faiss(n, k, metric_, dist, std::move(pos));
}

std::unique_ptr<LatentIndex> make_index(const std::string& kind, int64_t dim, Metric metric) {
  if (kind == "exact") return std::make_unique<ExactIndex>(dim, metric);
  if (kind == "ivf") return std::make_unique<IvfIndex>(dim, metric);
  if (kind == "faiss-flat") return std::make_unique<FaissFlatIndex>(dim, metric);
  if (kind == "hnsw") return std::make_unique<HnswIndex>(dim, metric);
  throw Error("unknown index kind '" + kind + "', expected exact, ivf, faiss-flat or hnsw");
}

}  // namespace episodic

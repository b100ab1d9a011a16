// index_bench — query latency and queries/s of the latent indexes versus
// memory size, beside FAISS's own exact index, in one table.
//
//   index_bench [--quick] [--dim 2000] [--sizes 1000,10000,100000,1000000]
//               [--indexes exact,faiss,ivf,hnsw] [--hnsw-m 16] [--ef-construction 200]
//               [--hnsw-storage int8] [--recall-queries 1000]
//
// Vectors are random but clustered like latents of action classes: 1000
// centres, each vector a centre plus Gaussian noise; queries come from the same
// distribution. Each index is built from the same vectors (generated chunk by
// chunk, so only one index is in memory at a time: 1e6 x 2000 float32 is 8 GB).
// Recall@1 / recall@10 of the approximate index are measured against the exact
// index's answers over --recall-queries queries (timings use the first 64).
// --hnsw-m and --hnsw-storage take lists: one graph per M and storage, each
// searched at four ef_search. A graph of rounded vectors is searched as a
// recall searches it: its candidates(10) hits ranked again by the exact
// vectors (kept apart, not counted in its memory), inside the timings.
// The exact search's bound is the stored latents' size over the memory read
// bandwidth the bench measures just before timing it (a parallel streaming
// sum over 2 GiB). Threads: OpenMP default (OMP_NUM_THREADS). "RSS MB" is the
// growth of the process's resident memory while the index was built (the
// index itself; generation buffers are freed before).
#include <malloc.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "clustered_latents.h"
#include "memory/latent_index.h"
#include "util/memory_tuning.h"

using namespace episodic;

namespace {

constexpr int64_t kChunk = 10000;

struct Data {
  int64_t dim;
  std::vector<float> centres;  // [kClusterCentres, dim]
  explicit Data(int64_t d) : dim(d), centres(bench::cluster_centres(d)) {}
  // Rows [r0, r0 + count) of the memory (seeded by row), or queries.
  void rows(int64_t r0, int64_t count, uint64_t stream, float* out) const {
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < count; ++i) bench::clustered_row(centres, dim, r0 + i, stream, out + i * dim);
  }
};

void fill(LatentIndex& index, const Data& data, int64_t n) {
  std::vector<float> buf(static_cast<size_t>(kChunk * data.dim));
  std::vector<int64_t> ids(static_cast<size_t>(kChunk));
  for (int64_t r0 = 0; r0 < n; r0 += kChunk) {
    const int64_t m = std::min(kChunk, n - r0);
    data.rows(r0, m, 1, buf.data());
    for (int64_t i = 0; i < m; ++i) ids[i] = r0 + i;
    index.add(buf.data(), ids.data(), m);
  }
}

struct Row {
  int64_t n;
  std::string index, note;
  double build_s = 0, single_ms = 0, batch_ms = 0, recall1 = -1, recall10 = -1, rss_mb = -1;
  double bandwidth_gbs = 0;  ///< exact rows: measured just before the timing
  bool batch_skipped = false;
};

// Resident memory of this process, MB (after giving freed heap back).
double rss_mb() {
  malloc_trim(0);
  double kb = 0;
  if (FILE* f = std::fopen("/proc/self/status", "r")) {
    char line[256];
    while (std::fgets(line, sizeof(line), f))
      if (std::strncmp(line, "VmRSS:", 6) == 0) kb = std::atof(line + 6);
    std::fclose(f);
  }
  return kb / 1024.0;
}

// An index searched as a recall searches it (memory/searcher.cc): one whose
// scores are rounded (HNSW's half and 8-bit storage) hands candidates(k)
// hits, which are scored again from the exact rows (cosine) and ranked, the
// best k kept. The timings include that re-rank.
struct Searchable {
  const LatentIndex& index;
  const std::vector<float>* exact = nullptr;  ///< [size, dim] normalised rows, by id
  Searchable(const LatentIndex& i, const std::vector<float>* x = nullptr) : index(i), exact(x) {}
  SearchResult search(const float* q, int64_t n, int64_t k) const {
    if (!exact || !index.rounded_scores()) return index.search(q, n, k);
    const int64_t dim = index.dim(), ask = std::min(index.size(), index.candidates(k));
    const SearchResult got = index.search(q, n, ask);
    SearchResult out;
    out.n = n;
    out.k = k;
    out.scores.assign(static_cast<size_t>(n * k), -std::numeric_limits<float>::infinity());
    out.ids.assign(static_cast<size_t>(n * k), -1);
    std::vector<float> qi(static_cast<size_t>(dim));
    std::vector<std::pair<float, int64_t>> hits;
    for (int64_t i = 0; i < n; ++i) {
      qi.assign(q + i * dim, q + (i + 1) * dim);
      normalize_rows(qi.data(), 1, dim);
      hits.clear();
      for (int64_t j = 0; j < ask && got.id(i, j) >= 0; ++j) {
        const float* x = exact->data() + got.id(i, j) * dim;
        float s = 0;
        for (int64_t l = 0; l < dim; ++l) s += qi[static_cast<size_t>(l)] * x[l];
        hits.push_back({-s, got.id(i, j)});
      }
      std::sort(hits.begin(), hits.end());
      for (size_t j = 0; j < hits.size() && static_cast<int64_t>(j) < k; ++j) {
        out.scores[static_cast<size_t>(i * k) + j] = -hits[j].first;
        out.ids[static_cast<size_t>(i * k) + j] = hits[j].second;
      }
    }
    return out;
  }
};

// Recall of the index's answers to all the queries against the exact ones.
void score_recall(const Searchable& index, const std::vector<float>& q, const SearchResult& truth, Row& r) {
  const SearchResult got = index.search(q.data(), truth.n, 10);
  int64_t hit1 = 0, hit10 = 0;
  for (int64_t i = 0; i < truth.n; ++i) {
    hit1 += got.id(i, 0) == truth.id(i, 0);
    for (int j = 0; j < 10; ++j)
      for (int l = 0; l < 10; ++l) hit10 += got.id(i, l) == truth.id(i, j);
  }
  r.recall1 = static_cast<double>(hit1) / static_cast<double>(truth.n);
  r.recall10 = static_cast<double>(hit10) / static_cast<double>(10 * truth.n);
}

// Median latency of single queries (at least 3, until ~budget seconds), and
// the best of a few runs of one batch of 64.
void measure(const Searchable& index, const std::vector<float>& q, int64_t dim, double budget, Row& row,
             SearchResult* batch_out, bool skip_batch = false) {
  std::vector<double> t;
  for (int64_t i = 0; i < 64; ++i) {
    const double t0 = bench::now_s();
    index.search(q.data() + i * dim, 1, 10);
    t.push_back(bench::now_s() - t0);
    double total = 0;
    for (double x : t) total += x;
    if (t.size() >= 3 && total > budget) break;
  }
  std::sort(t.begin(), t.end());
  row.single_ms = 1e3 * t[t.size() / 2];
  if (skip_batch) {
    row.batch_skipped = true;
    return;
  }
  double best = 1e30;
  for (int rep = 0; rep < 3; ++rep) {
    const double t0 = bench::now_s();
    SearchResult r = index.search(q.data(), 64, 10);
    best = std::min(best, bench::now_s() - t0);
    if (batch_out) *batch_out = std::move(r);
    if (best > budget) break;
  }
  row.batch_ms = 1e3 * best;
}

// Memory read bandwidth, GB/s: best of 5 parallel sums over 2 GiB of floats
// (OpenMP threads, as the exact search uses), touched once before timing.
// On 2 MiB pages where the kernel grants them (allocate_for_streaming, as the
// exact index keeps its latents): on 4 KiB pages the TLB misses alone cut
// the figure by a fifth.
double measure_read_bandwidth() {
  const size_t n = size_t{1} << 29;  // 2 GiB
  std::unique_ptr<float, decltype(&episodic::free_for_streaming)> buf(
      static_cast<float*>(episodic::allocate_for_streaming(n * sizeof(float))),
      &episodic::free_for_streaming);
#pragma omp parallel for schedule(static)
  for (size_t i = 0; i < n; ++i) buf.get()[i] = static_cast<float>(i & 7);
  double best = 0, sink = 0;
  for (int rep = 0; rep < 5; ++rep) {
    const double t0 = bench::now_s();
    double total = 0;
#pragma omp parallel for schedule(static) reduction(+ : total)
    for (int64_t blk = 0; blk < static_cast<int64_t>(n >> 16); ++blk) {
      // Four streams of 16 Ki floats at once, each its own accumulator (as
      // the exact search reads four latents at once).
      const float* p = buf.get() + (static_cast<size_t>(blk) << 16);
      float s0 = 0, s1 = 0, s2 = 0, s3 = 0;
#pragma omp simd reduction(+ : s0, s1, s2, s3)
      for (int i = 0; i < (1 << 14); ++i) {
        s0 += p[i];
        s1 += p[i + (1 << 14)];
        s2 += p[i + (2 << 14)];
        s3 += p[i + (3 << 14)];
      }
      total += s0 + s1 + s2 + s3;
    }
    best = std::max(best, static_cast<double>(n) * 4 / (bench::now_s() - t0) / 1e9);
    sink += total;
  }
  if (sink < 0) std::printf("%f\n", sink);  // keeps the sums
  return best;
}

std::vector<int64_t> parse_sizes(const std::string& s) {
  std::vector<int64_t> v;
  size_t p = 0;
  while (p < s.size()) {
    size_t q = s.find(',', p);
    if (q == std::string::npos) q = s.size();
    v.push_back(static_cast<int64_t>(std::stod(s.substr(p, q - p))));
    p = q + 1;
  }
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  episodic::keep_freed_memory_for_reuse();  // as the episodic tool runs (util/memory_tuning.h)
  bool quick = false;
  int64_t dim = 2000;
  std::vector<int64_t> sizes = {1000, 10000, 100000, 1000000};
  const HnswOptions hnsw_defaults;
  std::vector<int64_t> hnsw_m = {hnsw_defaults.m};
  int64_t ef_construction = hnsw_defaults.ef_construction, recall_queries = 1000;
  std::vector<HnswOptions::Storage> hnsw_storage{hnsw_defaults.storage};
  std::string indexes = ",exact,faiss,ivf,hnsw,";  // comma-framed, so names match whole
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--quick") quick = true;
    else if (a == "--dim" && i + 1 < argc) dim = std::stoll(argv[++i]);
    else if (a == "--sizes" && i + 1 < argc) sizes = parse_sizes(argv[++i]);
    else if (a == "--hnsw-m" && i + 1 < argc) hnsw_m = parse_sizes(argv[++i]);
    else if (a == "--ef-construction" && i + 1 < argc) ef_construction = std::stoll(argv[++i]);
    else if (a == "--hnsw-storage" && i + 1 < argc) {
      hnsw_storage.clear();
      std::stringstream ss(argv[++i]);
      for (std::string item; std::getline(ss, item, ',');)
        hnsw_storage.push_back(hnsw_storage_from_string(item));
    } else if (a == "--recall-queries" && i + 1 < argc)
      recall_queries = std::max<int64_t>(64, std::stoll(argv[++i]));
    else if (a == "--indexes" && i + 1 < argc) indexes = std::string(",") + argv[++i] + ",";
    else {
      std::fprintf(
          stderr,
          "usage: index_bench [--quick] [--dim D] [--sizes a,b,c] [--indexes exact,faiss,ivf,hnsw]\n"
          "                   [--hnsw-m a,b] [--ef-construction N] [--hnsw-storage float32,float16,int8]\n"
          "                   [--recall-queries N]\n");
      return 2;
    }
  }
  auto wanted = [&](const char* name) {
    return indexes.find(std::string(",") + name + ",") != std::string::npos;
  };
  if (quick) {
    std::vector<int64_t> kept;
    for (int64_t n : sizes)
      if (n < 1000000) kept.push_back(n);
      else std::printf("quick mode: skipping n = %lld (run without --quick for it)\n", (long long)n);
    sizes = kept;
  }
  std::printf(
      "index_bench: dim %lld, %lld clustered centres, k = 10, %d OpenMP threads, recall over %lld queries\n",
      (long long)dim, (long long)bench::kClusterCentres, omp_get_max_threads(), (long long)recall_queries);
  if (FILE* f = std::fopen("/proc/loadavg", "r")) {
    char buf[128] = {};
    if (std::fgets(buf, sizeof(buf), f)) std::printf("load average at start: %s", buf);
    std::fclose(f);
  }
  Data data(dim);
  // Queries: the first 64 are timed; all of them score recall.
  std::vector<float> q(static_cast<size_t>(recall_queries * dim));
  data.rows(0, recall_queries, 2, q.data());

  std::vector<Row> rows;
  double faiss_batch_s_per_row = 0;
  for (int64_t n : sizes) {
    const double budget = 2.0;
    // Exact (ours): also the ground truth for recall.
    SearchResult truth;
    {
      Row r{n, "exact (BLAS sgemm; streaming dot products below 8 queries)", ""};
      const double m0 = rss_mb();
      double t0 = bench::now_s();
      ExactIndex index(dim, Metric::kCosine);
      index.reserve(n);
      fill(index, data, n);
      r.build_s = bench::now_s() - t0;
      r.rss_mb = rss_mb() - m0;
      // The bound's bandwidth is measured right before the timing: this
      // machine's throughput can drift between minutes.
      r.bandwidth_gbs = measure_read_bandwidth();
      measure(index, q, dim, budget, r, nullptr);
      truth = index.search(q.data(), recall_queries, 10);
      rows.push_back(r);
    }
    if (wanted("faiss")) {
      Row r{n, "faiss IndexFlatIP", ""};
      const double m0 = rss_mb();
      double t0 = bench::now_s();
      FaissFlatIndex index(dim, Metric::kCosine);
      fill(index, data, n);
      r.build_s = bench::now_s() - t0;
      r.rss_mb = rss_mb() - m0;
      SearchResult got;
      // FAISS's batched flat search runs on the reference BLAS here: skip the
      // batch when the last size's batch, scaled by size, would exceed 5 min.
      const bool skip = faiss_batch_s_per_row * static_cast<double>(n) > 300.0;
      measure(index, q, dim, budget, r, &got, skip);
      if (!skip) {
        faiss_batch_s_per_row = r.batch_ms / 1e3 / static_cast<double>(n);
        int agree = 0;
        for (int64_t i = 0; i < 64; ++i) agree += got.id(i, 0) == truth.id(i, 0);
        r.recall1 = agree / 64.0;
      } else {
        r.note = "batch skipped: about " +
                 std::to_string(static_cast<int>(faiss_batch_s_per_row * static_cast<double>(n))) + " s";
      }
      rows.push_back(r);
    }
    if (wanted("ivf")) {
      IvfOptions o;  // library defaults, with nlist = sqrt(n) of the whole memory
      o.nlist = std::max<int64_t>(1, static_cast<int64_t>(std::sqrt(static_cast<double>(n))));
      const double m0 = rss_mb();
      IvfIndex index(dim, Metric::kCosine, o);
      double t0 = bench::now_s();
      // Train on the first rows (up to o.max_train), then add everything.
      const int64_t m = std::min(n, o.max_train);
      std::vector<float> sample(static_cast<size_t>(m * dim));
      data.rows(0, m, 1, sample.data());
      index.train(sample.data(), m);
      sample = {};
      fill(index, data, n);
      Row r{n, "ivf (faiss IVFFlat)", ""};
      r.build_s = bench::now_s() - t0;
      r.rss_mb = rss_mb() - m0;
      r.note = "nlist " + std::to_string(index.nlist()) + ", nprobe " + std::to_string(index.nprobe());
      measure(index, q, dim, budget, r, nullptr);
      score_recall(index, q, truth, r);
      rows.push_back(r);
    }
    std::vector<float> exact_rows;
    // HNSW (hnswlib graph), one per M and storage, each searched at four ef_search: the
    // recall a wider search buys, and what it costs per query.
    for (int64_t m : wanted("hnsw") ? hnsw_m : std::vector<int64_t>{})
      for (HnswOptions::Storage storage : hnsw_storage) {
        HnswOptions o;
        o.m = m;
        o.ef_construction = ef_construction;
        o.storage = storage;
        const double m0 = rss_mb();
        HnswIndex index(dim, Metric::kCosine, o);
        double t0 = bench::now_s();
        index.reserve(n);  // as the searcher builds it
        fill(index, data, n);
        const double build_s = bench::now_s() - t0, mb = rss_mb() - m0;
        // The exact rows the searcher re-ranks rounded hits from (not
        // counted in the graph's memory, as the searcher's latents are not).
        if (index.rounded_scores() && exact_rows.size() != static_cast<size_t>(n * dim)) {
          exact_rows.resize(static_cast<size_t>(n * dim));
          data.rows(0, n, 1, exact_rows.data());
          normalize_rows(exact_rows.data(), n, dim);
        }
        const Searchable searched(index, &exact_rows);
        for (int64_t ef : {int64_t{64}, int64_t{128}, int64_t{256}, int64_t{512}}) {
          index.set_ef_search(ef);
          Row r{n,
                "hnsw (hnswlib, M " + std::to_string(index.options().m) + ", ef_search " +
                    std::to_string(ef) + (ef == hnsw_defaults.ef_search ? ", the default" : "") + ")",
                "ef_construction " + std::to_string(index.options().ef_construction) + ", " +
                    to_string(index.options().storage)};
          r.build_s = build_s;
          r.rss_mb = mb;
          measure(searched, q, dim, budget, r, nullptr);
          score_recall(searched, q, truth, r);
          rows.push_back(r);
        }
        std::fflush(stdout);
      }
    std::fflush(stdout);
  }

  std::printf(
      "\n| n | index | build s | RSS MB | single query ms | single q/s | batch 64 ms | "
      "batch q/s | recall@1 | recall@10 | notes |\n"
      "|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const Row& r : rows) {
    char rec1[16] = "exact", rec10[16] = "exact";
    if (r.recall1 >= 0) std::snprintf(rec1, sizeof(rec1), "%.3f", r.recall1);
    if (r.recall10 >= 0) std::snprintf(rec10, sizeof(rec10), "%.3f", r.recall10);
    else if (r.recall1 >= 0) std::snprintf(rec10, sizeof(rec10), "-");
    std::string note = r.note;
    if (r.index.rfind("exact", 0) == 0) {
      char b[96];
      std::snprintf(b, sizeof(b), "bandwidth bound %.2f ms (%.1f GB/s measured)",
                    1e3 * static_cast<double>(r.n) * dim * 4 / (r.bandwidth_gbs * 1e9), r.bandwidth_gbs);
      note = b;
    }
    char batch_ms[32] = "skipped", batch_qs[32] = "-";
    if (!r.batch_skipped) {
      std::snprintf(batch_ms, sizeof(batch_ms), "%.2f", r.batch_ms);
      std::snprintf(batch_qs, sizeof(batch_qs), "%.0f", 64e3 / r.batch_ms);
    }
    std::printf("| %lld | %s | %.2f | %.0f | %.3f | %.0f | %s | %s | %s | %s | %s |\n", (long long)r.n,
                r.index.c_str(), r.build_s, r.rss_mb, r.single_ms, 1e3 / r.single_ms, batch_ms, batch_qs,
                rec1, rec10, note.c_str());
  }
  return 0;
}

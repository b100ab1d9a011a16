// One typed suite for every LatentIndex, against brute force in double precision.
#include "memory/latent_index.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <numeric>
#include <random>

#include "testing/temp_dir.h"
#include "util/error.h"

namespace episodic {
namespace {

std::vector<float> random_vectors(int64_t n, int64_t d, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g;
  std::vector<float> v(static_cast<size_t>(n * d));
  for (auto& x : v) x = g(rng);
  return v;
}

// Brute force: all (score, id) pairs of one query, best first.
std::vector<std::pair<double, int64_t>> brute(const std::vector<float>& x, const std::vector<int64_t>& ids,
                                              int64_t d, const float* q, Metric m) {
  std::vector<std::pair<double, int64_t>> all;
  double qn = 0;
  for (int64_t j = 0; j < d; ++j) qn += double(q[j]) * q[j];
  for (size_t i = 0; i < ids.size(); ++i) {
    double dot = 0, xn = 0, l2 = 0;
    for (int64_t j = 0; j < d; ++j) {
      const double a = x[i * d + j];
      dot += a * q[j];
      xn += a * a;
      l2 += (a - q[j]) * (a - q[j]);
    }
    all.emplace_back(m == Metric::kCosine ? dot / std::sqrt(xn * qn) : std::sqrt(l2), ids[i]);
  }
  std::sort(all.begin(), all.end(),
            [&](auto& a, auto& b) { return m == Metric::kCosine ? a.first > b.first : a.first < b.first; });
  return all;
}

template <typename T>
std::unique_ptr<LatentIndex> make(int64_t d, Metric m);
template <>
std::unique_ptr<LatentIndex> make<ExactIndex>(int64_t d, Metric m) {
  return std::make_unique<ExactIndex>(d, m);
}
template <>
std::unique_ptr<LatentIndex> make<FaissFlatIndex>(int64_t d, Metric m) {
  return std::make_unique<FaissFlatIndex>(d, m);
}
// IVF searching all of its cells is exact: the suite checks the plumbing
// (ids, padding, metrics, batching); its approximation is tested below.
template <>
std::unique_ptr<LatentIndex> make<IvfIndex>(int64_t d, Metric m) {
  IvfOptions o;
  o.nlist = 8;
  o.nprobe = 8;
  return std::make_unique<IvfIndex>(d, m, o);
}

// HNSW keeping as many candidates as the suite's memories hold visits the
// whole graph: exact, like IVF above; its approximation is tested below.
template <>
std::unique_ptr<LatentIndex> make<HnswIndex>(int64_t d, Metric m) {
  HnswOptions o;
  o.ef_search = 1000;
  o.storage = HnswOptions::Storage::kFloat32;  // exact scores; the rounded storages are tested below
  return std::make_unique<HnswIndex>(d, m, o);
}

template <typename T>
class LatentIndexTest : public ::testing::Test {};
using IndexTypes = ::testing::Types<ExactIndex, IvfIndex, FaissFlatIndex, HnswIndex>;
TYPED_TEST_SUITE(LatentIndexTest, IndexTypes);

void check_against_brute(LatentIndex& index, Metric m, int64_t n, int64_t d, int64_t nq, int64_t k) {
  auto x = random_vectors(n, d, 11);
  std::vector<int64_t> ids(n);
  for (int64_t i = 0; i < n; ++i) ids[i] = 1000 + 3 * i;  // caller-chosen ids
  index.add(x.data(), ids.data(), n);
  ASSERT_EQ(index.size(), n);
  ASSERT_EQ(index.dim(), d);
  auto q = random_vectors(nq, d, 12);
  SearchResult r = index.search(q.data(), nq, k);
  ASSERT_EQ(r.n, nq);
  ASSERT_EQ(r.k, k);
  for (int64_t i = 0; i < nq; ++i) {
    auto want = brute(x, ids, d, q.data() + i * d, m);
    for (int64_t j = 0; j < k; ++j) {
      EXPECT_EQ(r.id(i, j), want[j].second) << "query " << i << " rank " << j;
      EXPECT_NEAR(r.score(i, j), want[j].first, 1e-4 * (1 + std::abs(want[j].first)));
    }
  }
}

TYPED_TEST(LatentIndexTest, CosineEqualsBruteForce) {
  auto index = make<TypeParam>(24, Metric::kCosine);
  EXPECT_EQ(index->metric(), Metric::kCosine);
  check_against_brute(*index, Metric::kCosine, 600, 24, 9, 10);
}

TYPED_TEST(LatentIndexTest, EuclideanEqualsBruteForce) {
  auto index = make<TypeParam>(16, Metric::kEuclidean);
  check_against_brute(*index, Metric::kEuclidean, 500, 16, 7, 5);
}

TYPED_TEST(LatentIndexTest, PadsWithMinusOneWhenFewerThanK) {
  auto index = make<TypeParam>(8, Metric::kCosine);
  auto x = random_vectors(3, 8, 5);
  std::vector<int64_t> ids = {7, 8, 9};
  index->add(x.data(), ids.data(), 3);
  SearchResult r = index->search(x.data(), 1, 5);
  EXPECT_EQ(r.id(0, 0), 7);  // a vector is its own best match
  EXPECT_NEAR(r.score(0, 0), 1.0, 1e-5);
  for (int j = 0; j < 3; ++j) EXPECT_GE(r.id(0, j), 7);
  EXPECT_EQ(r.id(0, 3), -1);
  EXPECT_EQ(r.id(0, 4), -1);
  EXPECT_TRUE(std::isinf(r.score(0, 4)) && r.score(0, 4) < 0);
}

TYPED_TEST(LatentIndexTest, BatchEqualsSingleQueries) {
  auto index = make<TypeParam>(20, Metric::kCosine);
  auto x = random_vectors(300, 20, 6);
  std::vector<int64_t> ids(300);
  std::iota(ids.begin(), ids.end(), 0);
  index->add(x.data(), ids.data(), 300);
  auto q = random_vectors(5, 20, 7);
  SearchResult batch = index->search(q.data(), 5, 4);
  for (int64_t i = 0; i < 5; ++i) {
    SearchResult one = index->search(q.data() + i * 20, 1, 4);
    for (int j = 0; j < 4; ++j) {
      EXPECT_EQ(one.id(0, j), batch.id(i, j));
      EXPECT_NEAR(one.score(0, j), batch.score(i, j), 1e-5);
    }
  }
}

TYPED_TEST(LatentIndexTest, RejectsBadK) {
  auto index = make<TypeParam>(4, Metric::kCosine);
  auto x = random_vectors(50, 4, 8);
  std::vector<int64_t> ids(50);
  std::iota(ids.begin(), ids.end(), 0);
  index->add(x.data(), ids.data(), 50);
  EXPECT_THROW(index->search(x.data(), 1, 0), Error);
}

TEST(ExactIndex, ManyChunksEqualBruteForce) {
  // More rows than one GEMM chunk, so the per-thread top-k merge is exercised.
  ExactIndex index(6, Metric::kCosine);
  check_against_brute(index, Metric::kCosine, 9000, 6, 4, 7);
}

TEST(ExactIndex, EmptyIndexAndZeroQuery) {
  ExactIndex index(4, Metric::kCosine);
  std::vector<float> q(4, 0.0f);
  SearchResult r = index.search(q.data(), 1, 2);
  EXPECT_EQ(r.id(0, 0), -1);
  std::vector<float> x = {1, 0, 0, 0};
  int64_t id = 5;
  index.add(x.data(), &id, 1);
  r = index.search(q.data(), 1, 1);
  EXPECT_EQ(r.id(0, 0), 5);
  EXPECT_EQ(r.score(0, 0), 0.0f);
}

// Clustered data: 40 centres, points near them (like latents of classes).
std::vector<float> clustered(int64_t n, int64_t d, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g;
  auto centres = random_vectors(40, d, seed + 1);
  std::vector<float> v(static_cast<size_t>(n * d));
  for (int64_t i = 0; i < n; ++i) {
    const int64_t c = rng() % 40;
    for (int64_t j = 0; j < d; ++j) v[i * d + j] = centres[c * d + j] + 0.3f * g(rng);
  }
  return v;
}

TEST(IvfIndex, ApproximateRecallOnClusteredData) {
  const int64_t n = 4000, d = 32, nq = 50, k = 10;
  auto x = clustered(n, d, 21);
  std::vector<int64_t> ids(n);
  std::iota(ids.begin(), ids.end(), 0);
  ExactIndex exact(d, Metric::kCosine);
  exact.add(x.data(), ids.data(), n);
  IvfIndex ivf(d, Metric::kCosine);  // default nlist/nprobe
  ivf.add(x.data(), ids.data(), n);
  EXPECT_GT(ivf.nlist(), 1);
  EXPECT_LT(ivf.nprobe(), ivf.nlist());
  auto q = clustered(nq, d, 22);
  SearchResult a = exact.search(q.data(), nq, k), b = ivf.search(q.data(), nq, k);
  int hit1 = 0, hit10 = 0;
  for (int64_t i = 0; i < nq; ++i) {
    hit1 += a.id(i, 0) == b.id(i, 0);
    for (int64_t j = 0; j < k; ++j)
      for (int64_t l = 0; l < k; ++l) hit10 += a.id(i, j) == b.id(i, l);
  }
  EXPECT_GE(hit1, nq * 8 / 10) << "recall@1 " << double(hit1) / nq;
  EXPECT_GE(hit10, nq * k * 7 / 10) << "recall@10 " << double(hit10) / (nq * k);
}

TEST(IvfIndex, SaveLoadRoundTripAndCorruptFile) {
  testing::TempDir dir;
  const int64_t n = 800, d = 12;
  auto x = clustered(n, d, 31);
  std::vector<int64_t> ids(n);
  std::iota(ids.begin(), ids.end(), 100);
  IvfIndex ivf(d, Metric::kEuclidean);
  ivf.add(x.data(), ids.data(), n);
  ivf.save(dir / "a.faiss");
  auto loaded = IvfIndex::load(dir / "a.faiss", d, Metric::kEuclidean);
  EXPECT_EQ(loaded->size(), n);
  EXPECT_EQ(loaded->nprobe(), ivf.nprobe());
  SearchResult r1 = ivf.search(x.data(), 3, 4), r2 = loaded->search(x.data(), 3, 4);
  EXPECT_EQ(r1.ids, r2.ids);
  EXPECT_EQ(r1.scores, r2.scores);
  EXPECT_THROW(IvfIndex::load(dir / "a.faiss", d + 1, Metric::kEuclidean), Error);
  EXPECT_THROW(IvfIndex::load(dir / "a.faiss", d, Metric::kCosine), Error);
  const auto size = std::filesystem::file_size(dir / "a.faiss");
  std::filesystem::resize_file(dir / "a.faiss", size / 2);
  EXPECT_THROW(IvfIndex::load(dir / "a.faiss", d, Metric::kEuclidean), Error);
  std::ofstream(dir / "junk.faiss") << "not an index";
  EXPECT_THROW(IvfIndex::load(dir / "junk.faiss", d, Metric::kEuclidean), Error);
  EXPECT_THROW(IvfIndex::load(dir / "missing.faiss", d, Metric::kEuclidean), Error);
}

TEST(HnswIndex, ApproximateRecallOnClusteredData) {
  const int64_t n = 4000, d = 32, nq = 50, k = 10;
  auto x = clustered(n, d, 41);
  std::vector<int64_t> ids(n);
  std::iota(ids.begin(), ids.end(), 0);
  ExactIndex exact(d, Metric::kCosine);
  exact.add(x.data(), ids.data(), n);
  HnswIndex hnsw(d, Metric::kCosine);  // default graph and ef_search
  hnsw.add(x.data(), ids.data(), n);
  auto q = clustered(nq, d, 42);
  SearchResult a = exact.search(q.data(), nq, k), b = hnsw.search(q.data(), nq, k);
  int hit1 = 0, hit10 = 0;
  for (int64_t i = 0; i < nq; ++i) {
    hit1 += a.id(i, 0) == b.id(i, 0);
    for (int64_t j = 0; j < k; ++j)
      for (int64_t l = 0; l < k; ++l) hit10 += a.id(i, j) == b.id(i, l);
  }
  EXPECT_GE(hit1, nq * 9 / 10) << "recall@1 " << double(hit1) / nq;
  EXPECT_GE(hit10, nq * k * 8 / 10) << "recall@10 " << double(hit10) / (nq * k);
}

// Room made ahead is only room: a graph grows past it, a smaller reserve is
// a no-op, and every vector added is found.
TEST(HnswIndex, ReservedRoomGrowsAsNeeded) {
  const int64_t n = 300, d = 16;
  auto x = random_vectors(n, d, 53);
  std::vector<int64_t> ids(n);
  std::iota(ids.begin(), ids.end(), 0);
  HnswIndex index(d, Metric::kCosine);
  index.reserve(100);
  for (int64_t r0 = 0; r0 < n; r0 += 100) {
    index.add(x.data() + r0 * d, ids.data() + r0, 100);
    index.reserve(10);
  }
  EXPECT_EQ(index.size(), n);
  const SearchResult r = index.search(x.data(), n, 1);
  for (int64_t i = 0; i < n; ++i) EXPECT_EQ(r.id(i, 0), i);
}

// The graph counts what it holds: 8-bit codes take a quarter of the float
// components, so the 8-bit graph's bytes are well under half the float one's
// and above its codes alone.
TEST(HnswIndex, MemoryBytesFollowTheStorage) {
  const int64_t n = 500, d = 384;
  auto x = random_vectors(n, d, 57);
  std::vector<int64_t> ids(n);
  std::iota(ids.begin(), ids.end(), 0);
  std::map<HnswOptions::Storage, int64_t> bytes;
  for (auto storage :
       {HnswOptions::Storage::kFloat32, HnswOptions::Storage::kFloat16, HnswOptions::Storage::kInt8}) {
    HnswOptions o;
    o.storage = storage;
    HnswIndex index(d, Metric::kCosine, o);
    index.reserve(n);
    index.add(x.data(), ids.data(), n);
    bytes[storage] = index.memory_bytes();
  }
  const int64_t f32 = bytes[HnswOptions::Storage::kFloat32], f16 = bytes[HnswOptions::Storage::kFloat16],
                i8 = bytes[HnswOptions::Storage::kInt8];
  EXPECT_GT(f32, n * d * 4);
  EXPECT_GT(f16, n * d * 2);
  EXPECT_LT(f16, f32 * 6 / 10);
  EXPECT_GT(i8, n * d);
  EXPECT_LT(i8, f32 * 4 / 10);
  ExactIndex exact(d, Metric::kCosine);
  exact.add(x.data(), ids.data(), n);
  EXPECT_GE(exact.memory_bytes(), n * d * 4);
}

TEST(HnswIndex, RemoveAndAddAgain) {
  const int64_t n = 300, d = 16;
  auto x = random_vectors(n, d, 51);
  std::vector<int64_t> ids(n);
  std::iota(ids.begin(), ids.end(), 10);
  HnswOptions o;
  o.ef_search = 400;
  HnswIndex index(d, Metric::kCosine, o);
  index.add(x.data(), ids.data(), n);
  // Remove every third vector: none of them is found again, the rest are.
  std::vector<int64_t> gone;
  for (int64_t i = 0; i < n; i += 3) gone.push_back(ids[i]);
  EXPECT_EQ(index.remove(gone.data(), static_cast<int64_t>(gone.size())), static_cast<int64_t>(gone.size()));
  EXPECT_EQ(index.remove(gone.data(), 1), 0);  // already removed
  EXPECT_EQ(index.size(), n - static_cast<int64_t>(gone.size()));
  EXPECT_EQ(index.deleted(), static_cast<int64_t>(gone.size()));
  SearchResult r = index.search(x.data(), n, 5);
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t j = 0; j < 5; ++j) EXPECT_NE((r.id(i, j) - 10) % 3, 0) << "query " << i;
    if (i % 3 != 0) EXPECT_EQ(r.id(i, 0), ids[i]);
  }
  EXPECT_FALSE(index.contains(ids[0]));
  // Adding a removed id back makes it live again, with its new vector.
  auto y = random_vectors(1, d, 52);
  index.add(y.data(), &ids[0], 1);
  EXPECT_TRUE(index.contains(ids[0]));
  r = index.search(y.data(), 1, 1);
  EXPECT_EQ(r.id(0, 0), ids[0]);
  // The default storage's rounding (8-bit codes, latent_index.h): each
  // component of the normalised vector within half its step.
  ASSERT_EQ(o.storage, HnswOptions::Storage::kInt8);
  double nn = 0, top = 0;
  for (int64_t l = 0; l < d; ++l) nn += double(y[l]) * y[l];
  for (int64_t l = 0; l < d; ++l) top = std::max(top, std::abs(y[l]) / std::sqrt(nn));
  const double e = std::sqrt(double(d)) * (top / 127.0) / 2;
  EXPECT_NEAR(r.score(0, 0), 1.0, 1.1 * (2 * e + e * e));
}

TEST(HnswIndex, SaveLoadRoundTripAndCorruptFile) {
  testing::TempDir dir;
  const int64_t n = 500, d = 12;
  auto x = clustered(n, d, 61);
  std::vector<int64_t> ids(n);
  std::iota(ids.begin(), ids.end(), 100);
  HnswIndex index(d, Metric::kEuclidean);
  index.add(x.data(), ids.data(), n);
  int64_t gone = 105;
  index.remove(&gone, 1);
  index.save(dir / "a.hnsw");
  auto loaded = HnswIndex::load(dir / "a.hnsw", d, Metric::kEuclidean);
  EXPECT_EQ(loaded->size(), n - 1);
  EXPECT_FALSE(loaded->contains(gone));
  EXPECT_EQ(loaded->ef_search(), index.ef_search());
  SearchResult r1 = index.search(x.data(), 3, 4), r2 = loaded->search(x.data(), 3, 4);
  EXPECT_EQ(r1.ids, r2.ids);
  EXPECT_EQ(r1.scores, r2.scores);
  EXPECT_THROW(HnswIndex::load(dir / "a.hnsw", d + 1, Metric::kEuclidean), Error);
  EXPECT_THROW(HnswIndex::load(dir / "a.hnsw", d, Metric::kCosine), Error);
  // One flipped byte in the graph: refused, never searched.
  {
    std::fstream f(dir / "a.hnsw", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(200);
    char c = 0;
    f.read(&c, 1);
    f.seekp(200);
    c = static_cast<char>(c ^ 0x5a);
    f.write(&c, 1);
  }
  EXPECT_THROW(HnswIndex::load(dir / "a.hnsw", d, Metric::kEuclidean), Error);
  index.save(dir / "b.hnsw");
  std::filesystem::resize_file(dir / "b.hnsw", std::filesystem::file_size(dir / "b.hnsw") / 2);
  EXPECT_THROW(HnswIndex::load(dir / "b.hnsw", d, Metric::kEuclidean), Error);
  index.save(dir / "c.hnsw");
  std::filesystem::remove(dir / "c.hnsw.json");
  EXPECT_THROW(HnswIndex::load(dir / "c.hnsw", d, Metric::kEuclidean), Error);
  EXPECT_THROW(HnswIndex::load(dir / "missing.hnsw", d, Metric::kEuclidean), Error);
}

// Half storage: every score within the rounding of two half vectors (each
// component to 2^-11 of itself) of the exact one, for both metrics, at the
// dimensions the kernels handle in blocks (16, 32) and with a remainder (37),
// and the same first match as float storage on clustered data.
TEST(HnswIndex, HalfStorageScoresWithinItsRoundingOfTheExactOnes) {
  const HnswOptions::Storage storage = HnswOptions::Storage::kFloat16;
  for (Metric metric : {Metric::kCosine, Metric::kEuclidean})
    for (int64_t d : {int64_t{16}, int64_t{32}, int64_t{37}, int64_t{384}}) {
      const int64_t n = 400, nq = 20, k = 5;
      auto x = clustered(n, d, 71);
      auto q = clustered(nq, d, 72);
      std::vector<int64_t> ids(n);
      std::iota(ids.begin(), ids.end(), 0);
      HnswOptions o;
      o.ef_search = 1000;  // the whole graph: only the storage differs
      o.storage = storage;
      HnswIndex half(d, metric, o);
      half.add(x.data(), ids.data(), n);
      ExactIndex exact(d, metric);
      exact.add(x.data(), ids.data(), n);
      const SearchResult h = half.search(q.data(), nq, k), e = exact.search(q.data(), nq, k);
      int same_first = 0;
      for (int64_t i = 0; i < nq; ++i) {
        same_first += h.id(i, 0) == e.id(i, 0);
        const float* qi = q.data() + i * d;
        for (int64_t j = 0; j < k; ++j) {
          const float* xj = x.data() + h.id(i, j) * d;
          double qq = 0, xx = 0, qx = 0, dd = 0;
          for (int64_t l = 0; l < d; ++l) {
            qq += double(qi[l]) * qi[l];
            xx += double(xj[l]) * xj[l];
            qx += double(qi[l]) * xj[l];
            dd += (double(qi[l]) - xj[l]) * (double(qi[l]) - xj[l]);
          }
          // Each component rounded to within 2^-11 of itself: a unit-vector
          // dot product moves by at most 2 * 2^-11, a distance by at most
          // 2^-11 (|q| + |x|) (Cauchy-Schwarz); 10 % for the float sums.
          const double truth = metric == Metric::kCosine ? qx / std::sqrt(qq * xx) : std::sqrt(dd);
          const double bound = 1.1 * std::ldexp(1.0, -11) *
                               (metric == Metric::kCosine ? 2.0 : std::sqrt(qq) + std::sqrt(xx));
          EXPECT_NEAR(h.score(i, j), truth, bound) << to_string(storage) << " " << to_string(metric) << " d "
                                                   << d << " query " << i << " rank " << j;
        }
      }
      EXPECT_GE(same_first, nq * 9 / 10) << to_string(storage) << " " << to_string(metric) << " d " << d;
    }
  EXPECT_EQ(hnsw_storage_from_string("float16"), HnswOptions::Storage::kFloat16);
  EXPECT_EQ(hnsw_storage_from_string("int8"), HnswOptions::Storage::kInt8);
  EXPECT_STREQ(to_string(HnswOptions::Storage::kFloat32), "float32");
  EXPECT_STREQ(to_string(HnswOptions::Storage::kInt8), "int8");
  EXPECT_THROW(hnsw_storage_from_string("int4"), Error);
}

// 8-bit storage: every score within the rounding of the codes (each
// component of the stored, normalised for cosine, vector within half its
// step max|v| / 127) of the exact one, for both metrics, at dimensions with
// and without a remainder after the kernels' blocks. Its hits ranked again by
// the exact vectors, as the searcher does with candidates(k) of them, find
// the exact index's first match.
TEST(HnswIndex, Int8StorageScoresWithinItsStepsAndReRankedFindsTheFirstMatch) {
  for (Metric metric : {Metric::kCosine, Metric::kEuclidean})
    for (int64_t d : {int64_t{16}, int64_t{37}, int64_t{384}}) {
      const int64_t n = 400, nq = 20, k = 5;
      auto x = clustered(n, d, 73);
      auto q = clustered(nq, d, 74);
      std::vector<int64_t> ids(n);
      std::iota(ids.begin(), ids.end(), 0);
      HnswOptions o;
      o.ef_search = 1000;  // the whole graph: only the storage differs
      o.storage = HnswOptions::Storage::kInt8;
      HnswIndex codes(d, metric, o);
      codes.add(x.data(), ids.data(), n);
      ASSERT_TRUE(codes.rounded_scores());
      const int64_t ask = codes.candidates(k);
      EXPECT_GE(ask, 2 * k);
      ExactIndex exact(d, metric);
      exact.add(x.data(), ids.data(), n);
      const SearchResult h = codes.search(q.data(), nq, ask), e = exact.search(q.data(), nq, 1);
      const bool cosine = metric == Metric::kCosine;
      // A vector as stored: normalised for cosine; its step.
      auto as_stored = [&](const float* v, std::vector<double>& out) {
        out.assign(v, v + d);
        double nn = 0, top = 0;
        for (double c : out) nn += c * c;
        for (double& c : out) {
          if (cosine) c /= std::sqrt(nn);
          top = std::max(top, std::abs(c));
        }
        return top / 127.0;
      };
      int same_first = 0;
      std::vector<double> qv, xv;
      for (int64_t i = 0; i < nq; ++i) {
        const double sq = as_stored(q.data() + i * d, qv);
        std::vector<std::pair<double, int64_t>> ranked;
        for (int64_t j = 0; j < ask; ++j) {
          ASSERT_GE(h.id(i, j), 0);
          const double sx = as_stored(x.data() + h.id(i, j) * d, xv);
          double qx = 0, dd = 0, qq = 0, xx = 0;
          for (int64_t l = 0; l < d; ++l) {
            qx += qv[l] * xv[l];
            dd += (qv[l] - xv[l]) * (qv[l] - xv[l]);
            qq += qv[l] * qv[l];
            xx += xv[l] * xv[l];
          }
          // Each stored vector moves by at most sqrt(d) step / 2: a dot
          // product by |e_q||x| + |q||e_x| + |e_q||e_x|, a distance by
          // |e_q| + |e_x| (triangle inequality); 10 % for the float sums.
          const double eq = std::sqrt(double(d)) * sq / 2, ex = std::sqrt(double(d)) * sx / 2;
          const double truth = cosine ? qx : std::sqrt(dd);
          const double bound = 1.1 * (cosine ? eq * std::sqrt(xx) + ex * std::sqrt(qq) + eq * ex : eq + ex) +
                               1e-5;
          EXPECT_NEAR(h.score(i, j), truth, bound)
              << to_string(metric) << " d " << d << " query " << i << " rank " << j;
          ranked.push_back({cosine ? -truth : truth, h.id(i, j)});
        }
        std::sort(ranked.begin(), ranked.end());
        same_first += ranked[0].second == e.id(i, 0);
      }
      EXPECT_GE(same_first, nq * 19 / 20) << to_string(metric) << " d " << d;
    }
  HnswOptions h;
  h.storage = HnswOptions::Storage::kFloat16;
  HnswIndex half(8, Metric::kCosine, h);
  EXPECT_EQ(half.candidates(5), 5);  // half storage's rounding is fine enough
  HnswOptions o;
  o.storage = HnswOptions::Storage::kInt8;
  HnswIndex codes(3, Metric::kCosine, o);
  const float bad[] = {1.0f, std::numeric_limits<float>::quiet_NaN(), 0.0f};
  const int64_t id = 0;
  EXPECT_THROW(codes.add(bad, &id, 1), Error);
}

// Every 8-bit kernel the CPU runs gives the exact integer dot product, at
// lengths with and without a remainder after the SIMD blocks, and at the
// codes' extremes (no overflow of the pairwise 16-bit sums).
TEST(HnswIndex, Int8KernelsGiveTheExactIntegerDotProduct) {
  std::mt19937 rng(93);
  std::uniform_int_distribution<int> code(-127, 127);
  const auto kernels = detail::hnsw_int8_kernels();
  ASSERT_FALSE(kernels.empty());
  EXPECT_EQ(kernels.back(), "scalar");
  for (size_t n :
       {size_t{1}, size_t{15}, size_t{16}, size_t{31}, size_t{32}, size_t{33}, size_t{384}, size_t{2000}}) {
    std::vector<int8_t> a(n), b(n), lo(n, -127), hi(n, 127);
    int64_t dot = 0;
    for (size_t i = 0; i < n; ++i) {
      a[i] = static_cast<int8_t>(code(rng));
      b[i] = static_cast<int8_t>(code(rng));
      dot += int64_t{a[i]} * b[i];
    }
    for (const std::string& k : kernels) {
      EXPECT_EQ(detail::hnsw_int8_kernel(k, a.data(), b.data(), n), dot) << k << " n " << n;
      EXPECT_EQ(detail::hnsw_int8_kernel(k, lo.data(), lo.data(), n), int64_t{127 * 127} * int64_t(n))
          << k << " n " << n;
      EXPECT_EQ(detail::hnsw_int8_kernel(k, lo.data(), hi.data(), n), -int64_t{127 * 127} * int64_t(n))
          << k << " n " << n;
    }
  }
  EXPECT_THROW(detail::hnsw_int8_kernel("sse1", nullptr, nullptr, 0), Error);
}

// Every half kernel the CPU runs gives the double-precision result of the
// same half values (their products are exact in float; only the sums round),
// at lengths with and without a remainder after the SIMD blocks.
TEST(HnswIndex, HalfKernelsAgreeWithDoublePrecision) {
  std::mt19937 rng(91);
  std::normal_distribution<float> g;
  const auto kernels = detail::hnsw_half_kernels();
  ASSERT_FALSE(kernels.empty());
  EXPECT_EQ(kernels.back(), "scalar");
  for (size_t n :
       {size_t{1}, size_t{7}, size_t{8}, size_t{15}, size_t{16}, size_t{33}, size_t{384}, size_t{2000}}) {
    std::vector<uint16_t> a(n), b(n);
    double dot = 0, l2 = 0, mag = 0;
    for (size_t i = 0; i < n; ++i) {
      a[i] = detail::hnsw_to_half(g(rng));
      b[i] = detail::hnsw_to_half(g(rng));
    }
    // The half values back in double, through a round trip the scalar
    // kernel does not use: x * 1 as a dot product with a half one.
    const uint16_t one = detail::hnsw_to_half(1.0f);
    for (size_t i = 0; i < n; ++i) {
      const double ai = detail::hnsw_half_kernel("scalar", true, &a[i], &one, 1);
      const double bi = detail::hnsw_half_kernel("scalar", true, &b[i], &one, 1);
      dot += ai * bi;
      l2 += (ai - bi) * (ai - bi);
      mag += std::abs(ai * bi) + (ai - bi) * (ai - bi);
    }
    for (const std::string& k : kernels) {
      EXPECT_NEAR(detail::hnsw_half_kernel(k, true, a.data(), b.data(), n), dot, 1e-6 * mag + 1e-6)
          << k << " n " << n;
      EXPECT_NEAR(detail::hnsw_half_kernel(k, false, a.data(), b.data(), n), l2, 1e-6 * mag + 1e-6)
          << k << " n " << n;
    }
  }
  // Rounding to nearest even, and the half range.
  EXPECT_EQ(detail::hnsw_to_half(1.0f), 0x3C00);
  EXPECT_EQ(detail::hnsw_to_half(1.0f + std::ldexp(1.0f, -11)), 0x3C00);  // a tie: to the even 1.0
  EXPECT_EQ(detail::hnsw_to_half(-2.0f), 0xC000);
  EXPECT_EQ(detail::hnsw_to_half(1e6f), 0x7C00);  // beyond 65504: infinity
}

// The storage is part of the saved graph: a half index loads as one, and a
// description without it (saved before half storage existed) is float32.
TEST(HnswIndex, SavedStorageIsLoadedAndOlderDescriptionsAreFloat32) {
  testing::TempDir dir;
  const int64_t n = 300, d = 24;
  auto x = clustered(n, d, 81);
  std::vector<int64_t> ids(n);
  std::iota(ids.begin(), ids.end(), 0);
  HnswOptions o;
  for (HnswOptions::Storage storage : {HnswOptions::Storage::kFloat16, HnswOptions::Storage::kInt8}) {
    o.storage = storage;
    HnswIndex half(d, Metric::kCosine, o);
    half.add(x.data(), ids.data(), n);
    half.save(dir / "h.hnsw");
    auto loaded = HnswIndex::load(dir / "h.hnsw", d, Metric::kCosine);
    EXPECT_EQ(loaded->options().storage, storage);
    SearchResult a = half.search(x.data(), 4, 3), b = loaded->search(x.data(), 4, 3);
    EXPECT_EQ(a.ids, b.ids) << to_string(storage);
    EXPECT_EQ(a.scores, b.scores) << to_string(storage);
  }

  HnswOptions f;
  f.storage = HnswOptions::Storage::kFloat32;
  HnswIndex full(d, Metric::kCosine, f);
  full.add(x.data(), ids.data(), n);
  full.save(dir / "f.hnsw");
  // The description as the previous version wrote it: no "storage".
  const std::filesystem::path meta = dir / "f.hnsw.json";
  nlohmann::json description;
  {
    std::ifstream in(meta);
    description = nlohmann::json::parse(in);
  }
  ASSERT_EQ(description.erase("storage"), 1u);
  std::ofstream(meta) << description.dump(1) << "\n";
  auto old = HnswIndex::load(dir / "f.hnsw", d, Metric::kCosine);
  EXPECT_EQ(old->options().storage, HnswOptions::Storage::kFloat32);
  SearchResult c = full.search(x.data(), 4, 3), e = old->search(x.data(), 4, 3);
  EXPECT_EQ(c.ids, e.ids);
  EXPECT_EQ(c.scores, e.scores);
}

TEST(Metric, Names) {
  EXPECT_EQ(metric_from_string("cosine"), Metric::kCosine);
  EXPECT_EQ(metric_from_string("euclidean"), Metric::kEuclidean);
  EXPECT_THROW(metric_from_string("manhattan"), Error);
  EXPECT_THROW(make_index("annoy", 4, Metric::kCosine), Error);
  EXPECT_EQ(make_index("hnsw", 4, Metric::kCosine)->kind(), "hnsw");
}

}  // namespace
}  // namespace episodic

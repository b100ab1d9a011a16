// One typed suite for every LatentIndex, against brute force in double precision.
#include "memory/latent_index.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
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
  EXPECT_NEAR(r.score(0, 0), 1.0, 1e-5);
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

TEST(Metric, Names) {
  EXPECT_EQ(metric_from_string("cosine"), Metric::kCosine);
  EXPECT_EQ(metric_from_string("euclidean"), Metric::kEuclidean);
  EXPECT_THROW(metric_from_string("manhattan"), Error);
  EXPECT_THROW(make_index("annoy", 4, Metric::kCosine), Error);
  EXPECT_EQ(make_index("hnsw", 4, Metric::kCosine)->kind(), "hnsw");
}

}  // namespace
}  // namespace episodic

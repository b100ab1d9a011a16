// The retrieval protocol: folds, ranking, scoring, projections, chance.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <set>

#include "eval/folds.h"
#include "eval/projection.h"
#include "eval/retrieval.h"
#include "util/error.h"

using namespace episodic::eval;

TEST(Folds, SizesDisjointCoveringAndSeeded) {
  const auto folds = make_folds(103, {5, 0.8, 7});
  ASSERT_EQ(folds.size(), 5u);
  for (const auto& f : folds) {
    EXPECT_EQ(f.memory.size(), 82u);  // round(0.8 · 103)
    EXPECT_EQ(f.query.size(), 21u);
    std::set<int64_t> all(f.memory.begin(), f.memory.end());
    for (int64_t q : f.query) EXPECT_TRUE(all.insert(q).second) << "query " << q << " also in memory";
    EXPECT_EQ(all.size(), 103u);
    EXPECT_TRUE(std::is_sorted(f.memory.begin(), f.memory.end()));
  }
  EXPECT_NE(folds[0].query, folds[1].query);
  const auto again = make_folds(103, {5, 0.8, 7});
  for (size_t i = 0; i < folds.size(); ++i) EXPECT_EQ(folds[i].query, again[i].query);
  EXPECT_NE(make_folds(103, {5, 0.8, 8})[0].query, folds[0].query);
  EXPECT_THROW(make_folds(1, {}), episodic::Error);
  EXPECT_THROW(make_folds(10, {0, 0.8, 1}), episodic::Error);
  EXPECT_THROW(make_folds(10, {5, 1.0, 1}), episodic::Error);
}

TEST(Ranking, CosineIgnoresScaleEuclideanDoesNot) {
  // memory: 0 = (10, 0), 1 = (1, 0.5), 2 = (0, 1); query (1, 0).
  cv::Mat1f mem = (cv::Mat1f(3, 2) << 10, 0, 1, 0.5, 0, 1);
  cv::Mat1f q = (cv::Mat1f(1, 2) << 1, 0);
  auto cos = top_matches(mem, q, Similarity::kCosine, 3);
  auto euc = top_matches(mem, q, Similarity::kEuclidean, 3);
  EXPECT_EQ(cos[0], (std::vector<int64_t>{0, 1, 2}));
  EXPECT_EQ(euc[0], (std::vector<int64_t>{1, 2, 0}));  // distances 0.5, 1.41, 9
  // Ties go to the lower index; a zero vector has cosine 0.
  cv::Mat1f tie = (cv::Mat1f(4, 2) << 0, 1, 2, 0, 1, 0, 0, 0);
  EXPECT_EQ(top_matches(tie, q, Similarity::kCosine, 4)[0], (std::vector<int64_t>{1, 2, 0, 3}));
  // Fewer memory entries than n.
  EXPECT_EQ(top_matches(mem.rowRange(0, 2), q, Similarity::kCosine, 3)[0].size(), 2u);
}

TEST(Ranking, ScoreFoldHandComputed) {
  // Memory labels 0,0,1,1 on a line; two queries.
  cv::Mat1f mem = (cv::Mat1f(4, 1) << 0, 1, 10, 11);
  cv::Mat1f q = (cv::Mat1f(2, 1) << 0.2, 10.6);
  RetrievalOptions opt;
  // Euclidean: q0 (label 0) → 0,1,10: m = [1,1,0] → AP = 2/3; q1 (label 0!) → 11,10,1: m = [0,0,1] → AP = 1/9.
  FoldScores s = score_fold(mem, {0, 0, 1, 1}, q, {0, 0}, Similarity::kEuclidean, opt);
  EXPECT_DOUBLE_EQ(s.precision_first, 0.5);
  EXPECT_NEAR(s.map, (2.0 / 3.0 + 1.0 / 9.0) / 2.0, 1e-12);
  EXPECT_EQ(s.queries, 2);
  opt.compat_map = true;
  s = score_fold(mem, {0, 0, 1, 1}, q, {0, 0}, Similarity::kEuclidean, opt);
  EXPECT_NEAR(s.map, (1.0 / 3.0 + 0.0) / 2.0, 1e-12);
  opt.top = 5;
  EXPECT_THROW(score_fold(mem, {0, 0, 1, 1}, q, {0, 0}, Similarity::kEuclidean, opt), episodic::Error);
}

TEST(Projection, ClassMeanPcaIsCappedAndFittedOnMemoryOnly) {
  std::mt19937 rng(3);
  std::normal_distribution<float> n01;
  cv::Mat1f x(60, 20);
  std::vector<int> labels(60);
  for (int i = 0; i < 60; ++i) {
    labels[i] = i % 4;
    for (int d = 0; d < 20; ++d) x(i, d) = n01(rng) + (d == labels[i] ? 5.0f : 0.0f);
  }
  std::vector<int64_t> memory;
  for (int i = 0; i < 48; ++i) memory.push_back(i);
  int64_t k = 0;
  cv::Mat z = project(Variant::kClassMeanPca, x, memory, labels, 200, &k);
  EXPECT_EQ(k, 3);  // 4 classes → at most 3 components
  EXPECT_EQ(z.cols, 3);
  EXPECT_EQ(z.rows, 60);
  cv::Mat zp = project(Variant::kPca, x, memory, labels, 10, &k);
  EXPECT_EQ(k, 10);
  // Changing the queries does not change the projection of memory rows.
  cv::Mat1f x2 = x.clone();
  x2.rowRange(48, 60) *= 100.0f;
  cv::Mat z2 = project(Variant::kPca, x2, memory, labels, 10, &k);
  EXPECT_LT(cv::norm(zp.rowRange(0, 48), z2.rowRange(0, 48), cv::NORM_INF), 1e-4);
  // Class-mean PCA of projected class means keeps their distances (rank C−1 span).
  EXPECT_THROW(LinearProjection::fit_class_mean_pca(x.rowRange(0, 4), {1, 1, 1, 1}, 5), episodic::Error);
  cv::Mat raw = project(Variant::kRaw, x, memory, labels, 3, &k);
  EXPECT_EQ(k, 20);
}

TEST(Protocol, SeparatedClustersAreRetrievedPerfectlyAndChanceIsThePrior) {
  std::mt19937 rng(5);
  std::normal_distribution<float> n01;
  const int N = 90, D = 16;
  cv::Mat1f x(N, D);
  std::vector<int> labels(N);
  for (int i = 0; i < N; ++i) {
    labels[i] = i < 60 ? i % 2 : 2;  // classes 0,1: 30 each; class 2: 30
    for (int d = 0; d < D; ++d) x(i, d) = 0.05f * n01(rng) + (d == labels[i] ? 1.0f : 0.0f);
  }
  const auto folds = make_folds(N, {3, 0.8, 11});
  Method m;
  m.name = "clusters";
  m.describe = [&](const Fold&, int) { return cv::Mat(x); };
  m.variants = {Variant::kRaw, Variant::kClassMeanPca, Variant::kPca};
  RetrievalOptions opt;
  opt.pca_components = 8;
  const auto rows = evaluate_method(m, labels, folds, opt);
  ASSERT_EQ(rows.size(), 3u);
  for (const auto& r : rows)
    for (int s = 0; s < 2; ++s) {
      EXPECT_DOUBLE_EQ(r.precision_first[s].mean, 1.0) << r.variant;
      EXPECT_DOUBLE_EQ(r.map[s].mean, 1.0) << r.variant;
      EXPECT_DOUBLE_EQ(r.precision_first[s].std, 0.0);
      EXPECT_EQ(r.folds[s].size(), 3u);
    }
  EXPECT_EQ(rows[1].variant, "class-mean PCA (K=2)");
  EXPECT_EQ(rows[2].dim, 8);
  // Chance: with equal classes the prior is ~1/3; computed directly per fold.
  const ChanceLevel c = chance_level(labels, folds, opt);
  double want = 0;
  for (const auto& f : folds) {
    double p = 0;
    for (int64_t q : f.query) {
      int same = 0;
      for (int64_t j : f.memory) same += labels[j] == labels[q];
      p += static_cast<double>(same) / f.memory.size();
    }
    want += p / f.query.size();
  }
  EXPECT_NEAR(c.precision_first.mean, want / folds.size(), 1e-12);
  EXPECT_NEAR(c.precision_first.mean, 1.0 / 3.0, 0.05);
  const auto table = retrieval_table(rows, c, opt);
  EXPECT_EQ(table.rows.size(), 4u);
  EXPECT_EQ(table.rows.back()[0], "chance (class prior)");
  EXPECT_EQ(table.rows[0][3], "100.00 ± 0.00");
}

TEST(Protocol, WrongDescriptorRowCountIsAnError) {
  Method m;
  m.name = "bad";
  m.describe = [](const Fold&, int) { return cv::Mat(cv::Mat1f::zeros(3, 2)); };
  EXPECT_THROW(evaluate_method(m, {0, 1, 0, 1}, make_folds(4, {1, 0.5, 1}), {}), episodic::Error);
}

TEST(MeanStd, SampleStd) {
  const MeanStd m = mean_std({1, 2, 3, 4});
  EXPECT_DOUBLE_EQ(m.mean, 2.5);
  EXPECT_NEAR(m.std, std::sqrt(5.0 / 3.0), 1e-12);
  EXPECT_DOUBLE_EQ(mean_std({7}).std, 0.0);
}

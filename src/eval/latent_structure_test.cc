// Class × class similarity against a brute-force pairwise mean.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "eval/latent_structure.h"
#include "util/error.h"

using namespace episodic::eval;

TEST(ClassSimilarity, MatchesBruteForce) {
  std::mt19937 rng(9);
  std::normal_distribution<double> n01;
  const int N = 23, D = 7, C = 4;
  cv::Mat1d x(N, D);
  std::vector<int> labels(N);
  for (int i = 0; i < N; ++i) {
    labels[i] = (i * 7) % C;
    for (int d = 0; d < D; ++d) x(i, d) = n01(rng) + (d == labels[i] ? 2.0 : 0.0);
  }
  x.row(3).setTo(0);  // a zero vector counts as similarity 0
  const ClassSimilarity s = class_similarity(x, labels, C);
  double diag = 0, off = 0;
  for (int a = 0; a < C; ++a)
    for (int b = 0; b < C; ++b) {
      double sum = 0;
      int n = 0;
      for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
          if (labels[i] != a || labels[j] != b || i == j) continue;
          const double ni = cv::norm(x.row(i)), nj = cv::norm(x.row(j));
          sum += (ni > 0 && nj > 0) ? x.row(i).dot(x.row(j)) / (ni * nj) : 0.0;
          ++n;
        }
      EXPECT_NEAR(s.matrix.at<double>(a, b), sum / n, 1e-12) << a << "," << b;
      (a == b ? diag : off) += sum / n;
    }
  EXPECT_NEAR(s.mean_diagonal, diag / C, 1e-12);
  EXPECT_NEAR(s.mean_off_diagonal, off / (C * (C - 1)), 1e-12);
  EXPECT_GT(s.separation(), 0.1);  // offset clusters: intra-class pairs are closer
}

TEST(ClassSimilarity, SingletonAndEmptyClassesAreNaN) {
  cv::Mat1f x = (cv::Mat1f(3, 2) << 1, 0, 0, 1, 1, 1);
  const ClassSimilarity s = class_similarity(x, {0, 0, 1}, 3);
  EXPECT_TRUE(std::isnan(s.matrix.at<double>(1, 1)));  // one member: no pair
  EXPECT_TRUE(std::isnan(s.matrix.at<double>(2, 0)));  // empty class
  EXPECT_NEAR(s.matrix.at<double>(0, 0), 0.0, 1e-12);  // orthogonal pair
  EXPECT_NEAR(s.mean_diagonal, 0.0, 1e-12);
  EXPECT_THROW(class_similarity(x, {0, 0, 5}, 3), episodic::Error);
  EXPECT_THROW(class_similarity(x, {0, 0}, 3), episodic::Error);
}

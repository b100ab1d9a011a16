// Metric definitions checked on hand-computed cases and by enumeration.
#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>

#include "eval/retrieval_metrics.h"

using namespace episodic::eval;

TEST(RetrievalMetrics, AveragePrecisionHandComputed) {
  // m = [1,0,1]: P@1 = 1, P@3 = 2/3 → AP@3 = (1 + 2/3) / 3.
  EXPECT_DOUBLE_EQ(average_precision_at({1, 0, 1}, 3), (1.0 + 2.0 / 3.0) / 3.0);
  // m = [0,1,1]: (1/2 + 2/3) / 3.
  EXPECT_DOUBLE_EQ(average_precision_at({0, 1, 1}, 3), (0.5 + 2.0 / 3.0) / 3.0);
  EXPECT_DOUBLE_EQ(average_precision_at({1, 1, 1}, 3), 1.0);
  EXPECT_DOUBLE_EQ(average_precision_at({0, 0, 0}, 3), 0.0);
  EXPECT_DOUBLE_EQ(average_precision_at({1, 1, 0}, 3), 2.0 / 3.0);
  // A list shorter than n: missing places are misses.
  EXPECT_DOUBLE_EQ(average_precision_at({1}, 3), 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(precision_first({0, 1, 1}), 0.0);
  EXPECT_DOUBLE_EQ(precision_first({1}), 1.0);
  EXPECT_DOUBLE_EQ(precision_first({}), 0.0);
  EXPECT_DOUBLE_EQ(precision_at({1, 0, 1}, 2), 0.5);
}

TEST(RetrievalMetrics, CompatFormulaIsTheOriginalOffByOne) {
  // (1/3)[m1·m2 + ½(m1+m2)·m3]
  EXPECT_DOUBLE_EQ(compat_average_precision_at3({1, 0, 1}), 0.5 / 3.0);
  EXPECT_DOUBLE_EQ(compat_average_precision_at3({1, 1, 1}), 2.0 / 3.0);  // a perfect list scores 2/3
  EXPECT_DOUBLE_EQ(compat_average_precision_at3({1, 0, 0}), 0.0);        // a first hit alone scores 0
  EXPECT_DOUBLE_EQ(compat_average_precision_at3({1, 1, 0}), 1.0 / 3.0);
}

// Enumerates every ordered choice of 3 distinct memory entries out of M,
// s of them of the query's class: the exact mean under a random ranking.
static ChanceScores enumerate(int s, int M, bool compat) {
  double p1 = 0, ap = 0;
  int64_t count = 0;
  for (int a = 0; a < M; ++a)
    for (int b = 0; b < M; ++b)
      for (int c = 0; c < M; ++c) {
        if (a == b || b == c || a == c) continue;
        std::vector<int> m = {a < s, b < s, c < s};
        p1 += m[0];
        ap += compat ? compat_average_precision_at3(m) : average_precision_at(m, 3);
        ++count;
      }
  return {p1 / count, ap / count};
}

TEST(RetrievalMetrics, ChanceMatchesEnumeration) {
  for (int M : {3, 5, 8})
    for (int s = 0; s <= M; ++s)
      for (bool compat : {false, true}) {
        const ChanceScores want = enumerate(s, M, compat);
        const ChanceScores got = chance_scores(s, M, 3, compat);
        EXPECT_NEAR(got.precision_first, want.precision_first, 1e-12) << s << "/" << M;
        EXPECT_NEAR(got.map, want.map, 1e-12) << s << "/" << M << " compat=" << compat;
      }
}

// episodic/eval/retrieval_metrics.h — scores of one ranked list of matches.
//
// Usage:
//   std::vector<int> m = {1, 0, 1};                       // m_k: k-th match has the query's class
//   double p1 = episodic::eval::precision_first(m);        // 1
//   double ap = episodic::eval::average_precision_at(m, 3); // (1 + 2/3) / 3
//   double old = episodic::eval::compat_average_precision_at3(m);
//   auto chance = episodic::eval::chance_scores(12, 800, 3); // random ranking
//
// Definitions (docs/evaluation.md, "Retrieval"):
//   P@k  = (m_1 + … + m_k) / k
//   AP@n = (1/n) · Σ_{k=1..n} m_k · P@k
// A list shorter than n counts the missing places as m_k = 0.
// The original code computed (1/3)·[m_1·m_2 + ½(m_1+m_2)·m_3]; it is
// available only as compat_average_precision_at3 so that published numbers can
// be compared. Pure functions, thread-safe.
#pragma once

#include <cstdint>
#include <vector>

namespace episodic::eval {

/// m_1 (0 for an empty list).
double precision_first(const std::vector<int>& matches);

/// P@k = (m_1 + … + m_k) / k; places beyond the list count as 0. k >= 1.
double precision_at(const std::vector<int>& matches, int k);

/// AP@n = (1/n) Σ_{k≤n} m_k · P@k. n >= 1.
double average_precision_at(const std::vector<int>& matches, int n);

/// The original implementation's formula (off by one):
/// (1/3)·[m_1·m_2 + ½(m_1+m_2)·m_3]. For comparison with published numbers only.
double compat_average_precision_at3(const std::vector<int>& matches);

struct ChanceScores {
  double precision_first = 0;  ///< E[m_1]
  double map = 0;              ///< E[AP@n]
};

/// Expected scores when the memory is ranked at random (drawing without
/// replacement): the memory holds `same_class` entries of the query's class
/// among `memory_size`. With p = s/M and q = s(s-1)/(M(M-1)):
/// E[m_k] = p, E[m_i m_j] = q (i ≠ j), so E[m_k P@k] = (p + (k-1) q) / k.
/// `compat` gives the expectation of the compat formula instead.
ChanceScores chance_scores(int64_t same_class, int64_t memory_size, int n, bool compat = false);

}  // namespace episodic::eval

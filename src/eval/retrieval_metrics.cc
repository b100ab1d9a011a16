#include "eval/retrieval_metrics.h"

#include "util/error.h"

namespace episodic::eval {

namespace {
int m_at(const std::vector<int>& m, int k) {  // 1-based, 0 beyond the list
  return k >= 1 && k <= static_cast<int>(m.size()) && m[k - 1] != 0 ? 1 : 0;
}
}  // namespace

double precision_first(const std::vector<int>& matches) { return m_at(matches, 1); }

double precision_at(const std::vector<int>& matches, int k) {
  EPISODIC_CHECK(k >= 1, "k=" << k);
  int s = 0;
  for (int i = 1; i <= k; ++i) s += m_at(matches, i);
  return static_cast<double>(s) / k;
}

double average_precision_at(const std::vector<int>& matches, int n) {
  EPISODIC_CHECK(n >= 1, "n=" << n);
  double sum = 0;
  int hits = 0;
  for (int k = 1; k <= n; ++k) {
    hits += m_at(matches, k);
    if (m_at(matches, k)) sum += static_cast<double>(hits) / k;
  }
  return sum / n;
}

double compat_average_precision_at3(const std::vector<int>& matches) {
  const double m1 = m_at(matches, 1), m2 = m_at(matches, 2), m3 = m_at(matches, 3);
  return (m1 * m2 + 0.5 * (m1 + m2) * m3) / 3.0;
}

ChanceScores chance_scores(int64_t same_class, int64_t memory_size, int n, bool compat) {
  EPISODIC_CHECK(n >= 1, "n=" << n);
  ChanceScores c;
  if (memory_size <= 0 || same_class <= 0) return c;
  const double s = static_cast<double>(same_class), M = static_cast<double>(memory_size);
  const double p = s / M;
  const double q = memory_size > 1 ? s * (s - 1) / (M * (M - 1)) : 0.0;
  c.precision_first = p;
  if (compat) {
    // E[m1 m2] = q and E[½(m1+m2) m3] = q for three distinct places; a memory
    // of two entries has no third place.
    c.map = memory_size >= 3 ? 2.0 * q / 3.0 : q / 3.0;
    return c;
  }
  // Places beyond the memory size are 0.
  double sum = 0;
  for (int k = 1; k <= n && k <= memory_size; ++k) sum += (p + (k - 1) * q) / k;
  c.map = sum / n;
  return c;
}

}  // namespace episodic::eval

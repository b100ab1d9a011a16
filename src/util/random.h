// episodic/util/random.h — seeded random numbers that are the same on every
// platform, and the shuffles built on them.
//
// Usage:
//   episodic::SplitMix64 rng(seed);             // or std::mt19937_64 rng(seed)
//   double u = rng.uniform();                   // [0, 1)
//   uint64_t k = episodic::uniform_below(10, rng);    // [0, 10), no modulo bias
//   episodic::shuffle(order, rng);              // Fisher–Yates, in place
//   episodic::sample_prefix(items, 20, rng);    // items[0..20) a uniform sample
//   uint64_t s = episodic::mix_seed(seed, epoch);     // derived seed
//
// std::uniform_int_distribution and std::shuffle differ between standard
// libraries; everything a seed must reproduce (datasets, folds, subsets,
// epochs) goes through these instead. Any generator with operator() giving
// uniform 64-bit values works (SplitMix64, std::mt19937_64). Not for
// cryptography. Generators are not thread-safe; use one per thread.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "util/error.h"

namespace episodic {

/// The splitmix64 output function of state `x` (Steele et al. 2014): advances
/// x by the golden gamma and mixes it. splitmix64(x) is what a SplitMix64
/// seeded with x returns first.
inline uint64_t splitmix64(uint64_t x) {
  uint64_t z = x + 0x9e3779b97f4a7c15ull;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

/// A seed derived from two values (e.g. a run's seed and an epoch):
/// splitmix64(splitmix64(a) ^ b). Cheap, portable, well mixed.
inline uint64_t mix_seed(uint64_t a, uint64_t b) { return splitmix64(splitmix64(a) ^ b); }

/// splitmix64 as a generator: small, fast, the same sequence everywhere.
/// A UniformRandomBitGenerator (usable with <random> where portability does
/// not matter).
class SplitMix64 {
 public:
  using result_type = uint64_t;
  explicit SplitMix64(uint64_t seed) : s_(seed) {}
  uint64_t next() {
    const uint64_t z = splitmix64(s_);
    s_ += 0x9e3779b97f4a7c15ull;
    return z;
  }
  uint64_t operator()() { return next(); }
  static constexpr uint64_t min() { return 0; }
  static constexpr uint64_t max() { return std::numeric_limits<uint64_t>::max(); }
  /// Uniform in [a, b) from the top 53 bits.
  double uniform(double a = 0, double b = 1) { return a + (b - a) * ((next() >> 11) * 0x1.0p-53); }
  /// next() % n: for small n (bias < n / 2^64); use uniform_below for exact.
  int below(int n) { return static_cast<int>(next() % static_cast<uint64_t>(n)); }
  bool chance(double p) { return uniform() < p; }

 private:
  uint64_t s_;
};

/// Uniform integer in [0, bound) from `rng` without modulo bias (rejection
/// sampling). Precondition: bound > 0.
template <class Rng>
uint64_t uniform_below(uint64_t bound, Rng& rng) {
  EPISODIC_CHECK(bound > 0, "bound=0");
  // Draw until the value falls below the largest multiple of bound.
  const uint64_t limit = UINT64_MAX - (UINT64_MAX % bound);
  for (;;) {
    const uint64_t v = rng();
    if (v < limit) return v % bound;
  }
}

/// Fisher–Yates shuffle of `v` in place, from the back: for i = n-1 .. 1,
/// swap v[i] with v[uniform_below(i + 1)].
template <class T, class Rng>
void shuffle(std::vector<T>& v, Rng& rng) {
  for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[uniform_below(i, rng)]);
}

/// Makes v[0, k) a uniform random sample without replacement of v (partial
/// Fisher–Yates from the front: for i < k, swap v[i] with a uniform element of
/// v[i, n)); the rest of v holds the others. k is capped at v.size().
template <class T, class Rng>
void sample_prefix(std::vector<T>& v, size_t k, Rng& rng) {
  const size_t n = v.size();
  for (size_t i = 0; i < k && i < n; ++i) std::swap(v[i], v[i + uniform_below(n - i, rng)]);
}

}  // namespace episodic

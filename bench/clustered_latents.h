// episodic/bench/clustered_latents.h — the synthetic latents the index
// benchmarks search (index_bench, filter_bench): kClusterCentres Gaussian
// centres, each row a centre plus noise, every row and query seeded by its
// number, so a run is the same on every machine and thread count.
#pragma once

#include <chrono>
#include <cstdint>
#include <vector>

namespace episodic::bench {

constexpr int64_t kClusterCentres = 1000;

inline double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Fast deterministic Gaussian-ish noise (sum of 4 uniforms, variance 1).
struct Noise {
  uint64_t s;
  explicit Noise(uint64_t seed) : s(seed * 0x9E3779B97F4A7C15ull + 1) {}
  float uniform() {
    s ^= s << 13;
    s ^= s >> 7;
    s ^= s << 17;
    return static_cast<float>(s >> 40) / static_cast<float>(1ull << 24);
  }
  float gauss() { return (uniform() + uniform() + uniform() + uniform() - 2.0f) * 1.7320508f; }
};

/// The centres, [kClusterCentres, dim].
inline std::vector<float> cluster_centres(int64_t dim) {
  std::vector<float> c(static_cast<size_t>(kClusterCentres * dim));
  Noise n(7);
  for (auto& v : c) v = n.gauss();
  return c;
}

/// Row i of the memory (stream 1) or query i (stream 2) into out[dim];
/// returns its centre.
inline int64_t clustered_row(const std::vector<float>& centres, int64_t dim, int64_t i, uint64_t stream,
                             float* out) {
  Noise n(stream * 0x100000000ull + static_cast<uint64_t>(i));
  const int64_t c = static_cast<int64_t>(n.uniform() * kClusterCentres) % kClusterCentres;
  for (int64_t j = 0; j < dim; ++j) out[j] = centres[static_cast<size_t>(c * dim + j)] + 0.6f * n.gauss();
  return c;
}

}  // namespace episodic::bench

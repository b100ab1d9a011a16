#include "train/pseudo_labels.h"

#include <limits>
#include <vector>

#include "model/composite_model.h"
#include "util/error.h"
#include "util/random.h"

namespace episodic {

torch::Tensor motion_descriptors(const torch::Tensor& clips, int64_t size) {
  EPISODIC_CHECK(clips.dim() == 5 && clips.size(1) >= 2,
                 "clips must be [N, T >= 2, C, H, W], got " << clips.sizes());
  const int64_t n = clips.size(0), t = clips.size(1), c = clips.size(2), h = clips.size(3), w = clips.size(4);
  EPISODIC_CHECK(size >= 1 && h % size == 0 && w % size == 0,
                 "descriptor size " << size << " must divide the frames' " << w << "x" << h);
  torch::NoGradGuard ng;
  torch::Tensor x = clips.to(torch::kCPU, torch::kFloat32).reshape({n * t, c, h, w});
  x = torch::avg_pool2d(x, {h / size, w / size}).reshape({n, t, c, size, size});
  x = standardise_frames(x);
  torch::Tensor d = (x.narrow(1, 1, t - 1) - x.narrow(1, 0, t - 1)).reshape({n, -1});
  // Rows below kStill are float rounding of a clip without motion: zero, not
  // rounding noise blown up to unit length.
  constexpr double kStill = 1e-4;
  const torch::Tensor norm = d.norm(2, 1, true);
  return torch::where(norm > kStill, d / norm.clamp_min(kStill), torch::zeros_like(d));
}

torch::Tensor spherical_kmeans(const torch::Tensor& x_in, int64_t k, uint64_t seed, int max_iter) {
  EPISODIC_CHECK(x_in.dim() == 2, "k-means needs rows [N, D], got " << x_in.sizes());
  const int64_t n = x_in.size(0);
  if (k < 1 || k > n)
    throw Error("k-means: " + std::to_string(k) + " clusters for " + std::to_string(n) +
                " clips (need 1 <= k <= clips)");
  torch::NoGradGuard ng;
  torch::Tensor x = x_in.to(torch::kCPU, torch::kFloat64);
  x = x / x.norm(2, 1, true).clamp_min(1e-12);
  SplitMix64 rng(seed);

  // k-means++: each next centre drawn with probability ∝ (1 − max cos)².
  std::vector<int64_t> first = {static_cast<int64_t>(uniform_below(static_cast<uint64_t>(n), rng))};
  torch::Tensor centres = x.index_select(0, torch::tensor(first, torch::kLong));
  torch::Tensor best = (x.matmul(centres.t())).squeeze(1);  // [N] cos to the nearest centre
  while (centres.size(0) < k) {
    torch::Tensor d2 = (1.0 - best).clamp_min(0).pow(2);
    const double total = d2.sum().item<double>();
    int64_t pick = 0;
    if (total <= 0) {
      pick = static_cast<int64_t>(uniform_below(static_cast<uint64_t>(n), rng));
    } else {
      const double u = rng.uniform() * total;
      const double* p = d2.data_ptr<double>();
      double acc = 0;
      pick = n - 1;
      for (int64_t i = 0; i < n; ++i) {
        acc += p[i];
        if (acc > u) {
          pick = i;
          break;
        }
      }
    }
    torch::Tensor row = x.narrow(0, pick, 1);
    centres = torch::cat({centres, row}, 0);
    best = torch::maximum(best, x.matmul(row.t()).squeeze(1));
  }

  torch::Tensor assign = torch::full({n}, -1, torch::kLong);
  for (int it = 0; it < max_iter; ++it) {
    torch::Tensor sim = x.matmul(centres.t());  // [N, k]
    torch::Tensor next = sim.argmax(1);
    const bool same = torch::equal(next, assign);
    assign = next;
    if (same) break;
    // Unit-length means; an empty cluster takes the row farthest from its own centre.
    torch::Tensor sums = torch::zeros({k, x.size(1)}, torch::kFloat64).index_add_(0, assign, x);
    torch::Tensor counts = torch::bincount(assign, {}, k);
    torch::Tensor own = sim.gather(1, assign.unsqueeze(1)).squeeze(1);
    for (int64_t j = 0; j < k; ++j) {
      if (counts[j].item<int64_t>() > 0) continue;
      const int64_t far = own.argmin().item<int64_t>();
      sums[j] = x[far];
      own[far] = std::numeric_limits<double>::infinity();  // not taken twice
    }
    centres = sums / sums.norm(2, 1, true).clamp_min(1e-12);
  }
  return assign;
}

std::vector<std::vector<int64_t>> mutual_neighbours(const torch::Tensor& x_in, int64_t k) {
  EPISODIC_CHECK(x_in.dim() == 2, "neighbours need rows [N, D], got " << x_in.sizes());
  EPISODIC_CHECK(k >= 1, "neighbours: k must be >= 1, got " << k);
  const int64_t n = x_in.size(0);
  std::vector<std::vector<int64_t>> out(static_cast<size_t>(n));
  if (n < 2) return out;
  torch::NoGradGuard ng;
  torch::Tensor x = x_in.to(torch::kCPU, torch::kFloat32);
  const torch::Tensor norm = x.norm(2, 1, true);
  const torch::Tensor live = norm.squeeze(1) > 0;
  x = x / norm.clamp_min(1e-12);
  const int64_t kk = std::min(k, n - 1);
  constexpr int64_t kBlock = 2048;
  torch::Tensor top = torch::empty({n, kk}, torch::kLong);
  for (int64_t r0 = 0; r0 < n; r0 += kBlock) {
    const int64_t rows = std::min(kBlock, n - r0);
    torch::Tensor s = x.narrow(0, r0, rows).matmul(x.t());  // [rows, N]
    s.masked_fill_(~live.unsqueeze(0), -3.0);               // zero rows are nobody's neighbour
    s.index_put_({torch::arange(rows), torch::arange(r0, r0 + rows)}, -4.0);  // nor their own
    top.narrow(0, r0, rows).copy_(std::get<1>(s.topk(kk, 1, true, true)));
  }
  const auto t = top.accessor<int64_t, 2>();
  const auto alive = live.accessor<bool, 1>();
  for (int64_t i = 0; i < n; ++i) {
    if (!alive[i]) continue;
    for (int64_t a = 0; a < kk; ++a) {
      const int64_t j = t[i][a];
      if (!alive[j]) continue;
      for (int64_t b = 0; b < kk; ++b)
        if (t[j][b] == i) {
          out[static_cast<size_t>(i)].push_back(j);
          break;
        }
    }
  }
  return out;
}

}  // namespace episodic

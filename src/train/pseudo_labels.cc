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

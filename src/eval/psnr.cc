#include "eval/psnr.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "eval/retrieval.h"
#include "util/error.h"

namespace episodic::eval {

std::vector<float> mean_colour_frame(const std::vector<const float*>& frames, int height, int width) {
  EPISODIC_CHECK(!frames.empty(), "no input frames");
  const size_t px = static_cast<size_t>(height) * width;
  double sum[3] = {0, 0, 0};
  for (const float* f : frames)
    for (size_t i = 0; i < px; ++i)
      for (int c = 0; c < 3; ++c) sum[c] += f[i * 3 + c];
  const double denom = static_cast<double>(px) * frames.size();
  std::vector<float> out(px * 3);
  for (size_t i = 0; i < px; ++i)
    for (int c = 0; c < 3; ++c) out[i * 3 + c] = static_cast<float>(sum[c] / denom);
  return out;
}

PsnrTable::PsnrTable(int positions) : values_(static_cast<size_t>(std::max(0, positions))) {}

void PsnrTable::add(int position, double db) {
  EPISODIC_CHECK(position >= 0 && position < positions(), "position " << position);
  if (!(db < kPsnrCap)) {
    db = kPsnrCap;
    ++capped_;
  }
  values_[static_cast<size_t>(position)].push_back(db);
}

PsnrCurve PsnrTable::summary() const {
  PsnrCurve c;
  for (const auto& v : values_) {
    const MeanStd m = mean_std(v);
    c.mean.push_back(v.empty() ? std::numeric_limits<double>::quiet_NaN() : m.mean);
    c.std.push_back(m.std);
    c.count.push_back(static_cast<int64_t>(v.size()));
  }
  c.capped = capped_;
  return c;
}

}  // namespace episodic::eval

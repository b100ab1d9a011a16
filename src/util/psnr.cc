#include "util/psnr.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "util/error.h"

namespace episodic {

double psnr_from_mse(double mse, double peak) {
  EPISODIC_CHECK(mse >= 0 && peak > 0, "mse=" << mse << " peak=" << peak);
  if (mse == 0) return std::numeric_limits<double>::infinity();
  return 10.0 * std::log10(peak * peak / mse);
}

double psnr(const float* output, const float* truth, size_t n, double peak) {
  EPISODIC_CHECK(n > 0 && peak > 0, "n=" << n << " peak=" << peak);
  double se = 0;
  for (size_t i = 0; i < n; ++i) {
    const double o = std::clamp(static_cast<double>(output[i]), 0.0, peak);
    const double d = o - static_cast<double>(truth[i]);
    se += d * d;
  }
  return psnr_from_mse(se / static_cast<double>(n), peak);
}

double psnr_u8(const uint8_t* output, const uint8_t* truth, size_t n) {
  EPISODIC_CHECK(n > 0, "n=0");
  double se = 0;
  for (size_t i = 0; i < n; ++i) {
    const double d = static_cast<double>(output[i]) - static_cast<double>(truth[i]);
    se += d * d;
  }
  return psnr_from_mse(se / static_cast<double>(n), 255.0);
}

}  // namespace episodic

#include "eval/projection.h"

#include <algorithm>
#include <map>
#include <string>

#include "util/error.h"

namespace episodic::eval {

LinearProjection LinearProjection::fit_points(const cv::Mat& points, int k) {
  cv::Mat p64;
  points.convertTo(p64, CV_64F);
  const int cap = std::min({k, p64.rows - 1, p64.cols});
  // cv::PCA picks the n×n (scrambled) covariance when there are fewer points
  // than dimensions, so a few class means in 2000-d are cheap.
  cv::PCA pca(p64, cv::noArray(), cv::PCA::DATA_AS_ROW, cap);
  LinearProjection out;
  pca.mean.convertTo(out.mean_, CV_32F);
  pca.eigenvectors.rowRange(0, std::min(cap, pca.eigenvectors.rows)).convertTo(out.axes_, CV_32F);
  return out;
}

LinearProjection LinearProjection::fit_pca(const cv::Mat& rows, int k) {
  if (k < 1) throw Error("PCA: components must be >= 1, got " + std::to_string(k));
  if (rows.rows < 2) throw Error("PCA: need at least 2 memory entries, got " + std::to_string(rows.rows));
  return fit_points(rows, k);
}

LinearProjection LinearProjection::fit_class_mean_pca(const cv::Mat& rows, const std::vector<int>& labels,
                                                      int k) {
  if (k < 1) throw Error("class-mean PCA: components must be >= 1, got " + std::to_string(k));
  EPISODIC_CHECK(static_cast<int>(labels.size()) == rows.rows,
                 labels.size() << " labels for " << rows.rows << " rows");
  std::map<int, std::pair<cv::Mat, int>> sums;
  cv::Mat r64;
  rows.convertTo(r64, CV_64F);
  for (int i = 0; i < r64.rows; ++i) {
    if (labels[i] < 0) continue;
    auto& s = sums[labels[i]];
    if (s.first.empty()) s.first = cv::Mat::zeros(1, r64.cols, CV_64F);
    s.first += r64.row(i);
    ++s.second;
  }
  if (sums.size() < 2)
    throw Error("class-mean PCA: the memory split holds " + std::to_string(sums.size()) +
                " class(es); need at least 2");
  cv::Mat means(static_cast<int>(sums.size()), r64.cols, CV_64F);
  int c = 0;
  for (auto& [label, s] : sums) {
    cv::Mat mean_row = s.first / s.second;
    mean_row.copyTo(means.row(c++));
  }
  return fit_points(means, k);
}

cv::Mat LinearProjection::apply(const cv::Mat& x) const {
  cv::Mat xf;
  x.convertTo(xf, CV_32F);
  if (xf.cols != mean_.cols)
    throw Error("PCA: input has " + std::to_string(xf.cols) + " dimensions, the projection expects " +
                std::to_string(mean_.cols));
  cv::Mat centred = xf - cv::repeat(mean_, xf.rows, 1);
  cv::Mat out;
  cv::gemm(centred, axes_, 1.0, cv::noArray(), 0.0, out, cv::GEMM_2_T);
  return out;
}

}  // namespace episodic::eval

// episodic/eval/projection.h — PCA projections fitted on a memory split.
//
// Usage:
//   auto p = episodic::eval::LinearProjection::fit_class_mean_pca(memory_rows, labels, 200);
//   cv::Mat z = p.apply(all_rows);                    // [N, p.components()]
//
// fit_pca: plain PCA on all rows (centred on their mean), K capped at
// min(k, rows − 1, dim). fit_class_mean_pca: the paper's trick — PCA on the
// class-mean vectors (centred on the mean of the class means), K capped at
// min(k, classes − 1, dim). apply(x) = (x − mean) · axesᵀ, no whitening, the
// same transform the memory's recall path applies (memory/pca.h).
// Rows are CV_32F; the fit runs in double precision.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

namespace episodic::eval {

class LinearProjection {
 public:
  /// Throws episodic::Error for k < 1 or fewer than 2 rows.
  static LinearProjection fit_pca(const cv::Mat& rows, int k);
  /// Throws episodic::Error for k < 1 or fewer than 2 classes.
  static LinearProjection fit_class_mean_pca(const cv::Mat& rows, const std::vector<int>& labels, int k);

  int64_t components() const { return axes_.rows; }
  /// x: [n, dim] → [n, components()] CV_32F.
  cv::Mat apply(const cv::Mat& x) const;

 private:
  static LinearProjection fit_points(const cv::Mat& points, int k);
  cv::Mat mean_;  ///< [1, dim] CV_32F
  cv::Mat axes_;  ///< [components, dim] CV_32F
};

}  // namespace episodic::eval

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
// A thin cv::Mat adapter over memory/pca.h (episodic::Pca), so evaluation
// and recall use one implementation. Rows are CV_32F.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

#include "memory/pca.h"

namespace episodic::eval {

class LinearProjection {
 public:
  /// Throws episodic::Error for k < 1 or fewer than 2 rows (from Pca::fit).
  static LinearProjection fit_pca(const cv::Mat& rows, int k);
  /// Throws episodic::Error for k < 1 or fewer than 2 classes.
  static LinearProjection fit_class_mean_pca(const cv::Mat& rows, const std::vector<int>& labels, int k);

  int64_t components() const { return pca_.components(); }
  /// x: [n, dim] → [n, components()] CV_32F.
  cv::Mat apply(const cv::Mat& x) const;

 private:
  Pca pca_;
};

}  // namespace episodic::eval

#include "eval/projection.h"

#include <cstring>
#include <string>

#include "util/error.h"

namespace episodic::eval {

namespace {
Matrix to_matrix(const cv::Mat& m) {
  cv::Mat f;
  m.convertTo(f, CV_32F);
  if (!f.isContinuous()) f = f.clone();
  Matrix out(f.rows, f.cols);
  std::memcpy(out.data.data(), f.ptr<float>(0), out.data.size() * sizeof(float));
  return out;
}
}  // namespace

LinearProjection LinearProjection::fit_pca(const cv::Mat& rows, int k) {
  LinearProjection p;
  p.pca_ = Pca::fit(to_matrix(rows), k);
  return p;
}

LinearProjection LinearProjection::fit_class_mean_pca(const cv::Mat& rows, const std::vector<int>& labels,
                                                      int k) {
  EPISODIC_CHECK(static_cast<int>(labels.size()) == rows.rows, labels.size()
                                                                   << " labels for " << rows.rows << " rows");
  LinearProjection p;
  p.pca_ = Pca::fit_class_mean(to_matrix(rows), labels, k);
  return p;
}

cv::Mat LinearProjection::apply(const cv::Mat& x) const {
  const Matrix z = pca_.transform(to_matrix(x));
  cv::Mat out(static_cast<int>(z.rows), static_cast<int>(z.cols), CV_32F);
  if (!z.data.empty()) std::memcpy(out.ptr<float>(0), z.data.data(), z.data.size() * sizeof(float));
  return out;
}

}  // namespace episodic::eval

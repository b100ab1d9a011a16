#include "eval/latent_structure.h"

#include <cmath>
#include <limits>
#include <string>

#include "util/error.h"

namespace episodic::eval {

ClassSimilarity class_similarity(const cv::Mat& x_in, const std::vector<int>& labels, int num_classes) {
  if (static_cast<int>(labels.size()) != x_in.rows)
    throw Error("class similarity: " + std::to_string(labels.size()) + " labels for " +
                std::to_string(x_in.rows) + " vectors");
  if (num_classes < 1) throw Error("class similarity: no classes");
  cv::Mat x;
  x_in.convertTo(x, CV_64F);
  ClassSimilarity out;
  out.counts.assign(static_cast<size_t>(num_classes), 0);
  cv::Mat sums = cv::Mat::zeros(num_classes, x.cols, CV_64F);
  std::vector<double> unit_sq(static_cast<size_t>(num_classes), 0.0);  // Σ |u_i|² (1 or 0)
  for (int i = 0; i < x.rows; ++i) {
    const int c = labels[i];
    if (c < 0 || c >= num_classes)
      throw Error("class similarity: vector " + std::to_string(i) + " has label " + std::to_string(c) +
                  ", expected 0.." + std::to_string(num_classes - 1));
    const double n = cv::norm(x.row(i));
    ++out.counts[c];
    if (n > 0) {
      sums.row(c) += x.row(i) / n;
      unit_sq[c] += 1.0;
    }
  }
  cv::Mat dots = sums * sums.t();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  out.matrix = cv::Mat(num_classes, num_classes, CV_64F, cv::Scalar(nan));
  double diag = 0, off = 0;
  int64_t nd = 0, no = 0;
  for (int a = 0; a < num_classes; ++a)
    for (int b = 0; b < num_classes; ++b) {
      const double na = static_cast<double>(out.counts[a]), nb = static_cast<double>(out.counts[b]);
      double v = nan;
      if (a == b) {
        if (na >= 2) v = (dots.at<double>(a, a) - unit_sq[a]) / (na * (na - 1));
      } else if (na >= 1 && nb >= 1) {
        v = dots.at<double>(a, b) / (na * nb);
      }
      out.matrix.at<double>(a, b) = v;
      if (std::isnan(v)) continue;
      if (a == b) diag += v, ++nd;
      else off += v, ++no;
    }
  out.mean_diagonal = nd ? diag / nd : nan;
  out.mean_off_diagonal = no ? off / no : nan;
  return out;
}

}  // namespace episodic::eval

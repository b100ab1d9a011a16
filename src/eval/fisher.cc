#include "eval/fisher.h"

#include <opencv2/ml.hpp>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <string>

#include "util/error.h"
#include "util/random.h"

namespace episodic::eval {

FisherEncoder FisherEncoder::from_gmm(cv::Mat means, cv::Mat variances, std::vector<double> weights) {
  FisherEncoder e;
  means.convertTo(e.means_, CV_64F);
  variances.convertTo(e.vars_, CV_64F);
  e.weights_ = std::move(weights);
  EPISODIC_CHECK(e.means_.size() == e.vars_.size() && static_cast<int>(e.weights_.size()) == e.means_.rows,
                 "inconsistent mixture parameters");
  return e;
}

FisherEncoder FisherEncoder::fit(const std::vector<cv::Mat>& locals, const FisherOptions& opt) {
  int64_t total = 0;
  int dim = -1;
  for (const auto& m : locals) {
    if (m.empty()) continue;
    if (dim < 0) dim = m.cols;
    EPISODIC_CHECK(m.cols == dim, "local descriptors of size " << m.cols << " and " << dim);
    total += m.rows;
  }
  if (total < 4)
    throw Error("Fisher vocabulary: the memory split has " + std::to_string(total) +
                " local descriptors; need at least 4 to fit a mixture");
  // Seeded sample of (clip, row) pairs without replacement.
  std::vector<std::pair<int, int>> all;
  all.reserve(static_cast<size_t>(total));
  for (size_t c = 0; c < locals.size(); ++c)
    for (int r = 0; r < locals[c].rows; ++r) all.emplace_back(static_cast<int>(c), r);
  std::mt19937_64 rng(opt.seed);
  const int64_t n = std::min<int64_t>(total, std::max(4, opt.max_samples));
  sample_prefix(all, static_cast<size_t>(n), rng);
  cv::Mat sample(static_cast<int>(n), dim, CV_64F);
  for (int64_t i = 0; i < n; ++i) {
    const auto [c, r] = all[static_cast<size_t>(i)];
    locals[c].row(r).convertTo(sample.row(static_cast<int>(i)), CV_64F);
  }

  FisherEncoder e;
  if (opt.descriptor_pca > 0 && opt.descriptor_pca < dim) {
    const int k = std::min<int>(opt.descriptor_pca, static_cast<int>(n) - 1);
    cv::PCA pca(sample, cv::noArray(), cv::PCA::DATA_AS_ROW, k);
    e.pca_mean_ = pca.mean.clone();
    e.pca_axes_ = pca.eigenvectors.clone();
    cv::Mat reduced;
    cv::gemm(sample - cv::repeat(e.pca_mean_, sample.rows, 1), e.pca_axes_, 1.0, cv::noArray(), 0.0, reduced,
             cv::GEMM_2_T);
    sample = reduced;
  }
  const int K = std::max(1, std::min<int>(opt.components, static_cast<int>(n / 2)));
  cv::Ptr<cv::ml::EM> em = cv::ml::EM::create();
  em->setClustersNumber(K);
  em->setCovarianceMatrixType(cv::ml::EM::COV_MAT_DIAGONAL);
  em->setTermCriteria(cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS,
                                       std::max(1, opt.em_iterations), 1e-6));
  cv::theRNG().state = opt.seed ? opt.seed : 1;  // k-means initialisation inside EM
  if (!em->trainEM(sample))
    throw Error("Fisher vocabulary: EM did not converge on " + std::to_string(n) + " descriptors of size " +
                std::to_string(sample.cols));
  em->getMeans().convertTo(e.means_, CV_64F);
  cv::Mat w = em->getWeights();
  w.convertTo(w, CV_64F);
  e.weights_.assign(w.ptr<double>(0), w.ptr<double>(0) + w.total());
  std::vector<cv::Mat> covs;
  em->getCovs(covs);
  // Variance floor relative to the per-dimension sample variance.
  cv::Mat mu, var;
  cv::reduce(sample, mu, 0, cv::REDUCE_AVG);
  cv::Mat centred = sample - cv::repeat(mu, sample.rows, 1);
  cv::reduce(centred.mul(centred), var, 0, cv::REDUCE_AVG);
  e.vars_ = cv::Mat(K, sample.cols, CV_64F);
  for (int k = 0; k < K; ++k)
    for (int d = 0; d < sample.cols; ++d) {
      const double floor = std::max(1e-12, opt.variance_floor * var.at<double>(0, d));
      e.vars_.at<double>(k, d) = std::max(covs[k].at<double>(d, d), floor);
    }
  return e;
}

std::vector<float> FisherEncoder::encode(const cv::Mat& locals_in) const {
  const int K = means_.rows, D = means_.cols;
  std::vector<float> out(static_cast<size_t>(2 * K * D), 0.0f);
  if (locals_in.empty() || locals_in.rows == 0) return out;
  cv::Mat x;
  locals_in.convertTo(x, CV_64F);
  if (!pca_axes_.empty()) {
    EPISODIC_CHECK(x.cols == pca_mean_.cols,
                   "local descriptors of size " << x.cols << ", expected " << pca_mean_.cols);
    cv::Mat r;
    cv::gemm(x - cv::repeat(pca_mean_, x.rows, 1), pca_axes_, 1.0, cv::noArray(), 0.0, r, cv::GEMM_2_T);
    x = r;
  }
  EPISODIC_CHECK(x.cols == D, "local descriptors of size " << x.cols << ", the vocabulary has " << D);
  std::vector<double> log_norm(K), g(static_cast<size_t>(2 * K * D), 0.0);
  for (int k = 0; k < K; ++k) {
    double s = std::log(std::max(weights_[k], 1e-300));
    for (int d = 0; d < D; ++d) s -= 0.5 * std::log(2.0 * M_PI * vars_.at<double>(k, d));
    log_norm[k] = s;
  }
  std::vector<double> lp(K);
  for (int i = 0; i < x.rows; ++i) {
    const double* xi = x.ptr<double>(i);
    double best = -INFINITY;
    for (int k = 0; k < K; ++k) {
      const double* m = means_.ptr<double>(k);
      const double* v = vars_.ptr<double>(k);
      double q = 0;
      for (int d = 0; d < D; ++d) q += (xi[d] - m[d]) * (xi[d] - m[d]) / v[d];
      lp[k] = log_norm[k] - 0.5 * q;
      best = std::max(best, lp[k]);
    }
    double z = 0;
    for (int k = 0; k < K; ++k) z += std::exp(lp[k] - best);
    for (int k = 0; k < K; ++k) {
      const double gamma = std::exp(lp[k] - best) / z;
      if (gamma < 1e-12) continue;
      const double* m = means_.ptr<double>(k);
      const double* v = vars_.ptr<double>(k);
      double* gm = g.data() + static_cast<size_t>(k) * D;
      double* gs = g.data() + static_cast<size_t>(K + k) * D;
      for (int d = 0; d < D; ++d) {
        const double u = (xi[d] - m[d]) / std::sqrt(v[d]);
        gm[d] += gamma * u;
        gs[d] += gamma * (u * u - 1.0);
      }
    }
  }
  const double N = x.rows;
  double norm2 = 0;
  for (int k = 0; k < K; ++k) {
    const double w = std::max(weights_[k], 1e-300);
    for (int d = 0; d < D; ++d) {
      double& a = g[static_cast<size_t>(k) * D + d];
      double& b = g[static_cast<size_t>(K + k) * D + d];
      a /= N * std::sqrt(w);
      b /= N * std::sqrt(2.0 * w);
    }
  }
  for (double& v : g) {
    v = (v < 0 ? -1.0 : 1.0) * std::sqrt(std::fabs(v));
    norm2 += v * v;
  }
  const double inv = norm2 > 0 ? 1.0 / std::sqrt(norm2) : 0.0;
  for (size_t i = 0; i < g.size(); ++i) out[i] = static_cast<float>(g[i] * inv);
  return out;
}

}  // namespace episodic::eval

// episodic/eval/fisher.h — Fisher vectors of local descriptors (SIFT, HOG/HOF).
//
// Usage:
//   episodic::eval::FisherOptions opt;          // 32 Gaussians, PCA to 64-d
//   auto enc = episodic::eval::FisherEncoder::fit(memory_locals, opt);   // memory split only
//   std::vector<float> fv = enc.encode(clip_locals);                    // [enc.dim()]
//
// The vocabulary is a Gaussian mixture with diagonal covariances fitted by EM
// (cv::ml::EM) on a seeded sample of the memory clips' local descriptors,
// after an optional PCA of the descriptors fitted on the same sample.
// Encoding (Perronnin et al. 2010): for N local descriptors x with
// posteriors γ_k(x),
//   G_μk = 1/(N√w_k)   Σ γ_k(x) (x − μ_k)/σ_k
//   G_σk = 1/(N√(2w_k)) Σ γ_k(x) [(x − μ_k)²/σ_k² − 1]
// concatenated (2·K·D values), then power-normalised (sign(z)·√|z|) and
// L2-normalised. A clip without local descriptors gets the zero vector.
// Thread-safety: a fitted encoder is immutable; encode() may run concurrently.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

namespace episodic::eval {

struct FisherOptions {
  int components = 32;           ///< Gaussians K (capped by the sample size)
  int descriptor_pca = 64;       ///< reduce local descriptors to this size first; 0 = keep
  int max_samples = 50000;       ///< local descriptors used to fit PCA and GMM
  int em_iterations = 100;       ///< EM iteration limit
  double variance_floor = 1e-4;  ///< lower bound of σ² relative to the sample variance
  uint64_t seed = 1;             ///< sampling and k-means initialisation
};

class FisherEncoder {
 public:
  /// locals: local descriptors of each memory clip ([n_i, d] CV_32F, n_i may
  /// be 0). Throws episodic::Error when there are fewer descriptors than
  /// 2 per Gaussian of a 2-component mixture (nothing to fit).
  static FisherEncoder fit(const std::vector<cv::Mat>& locals, const FisherOptions& opt);

  /// Fisher vector of one clip's local descriptors ([n, d], any n >= 0).
  std::vector<float> encode(const cv::Mat& locals) const;

  int components() const { return means_.rows; }
  int local_dim() const { return means_.cols; }
  int dim() const { return 2 * means_.rows * means_.cols; }
  const cv::Mat& means() const { return means_; }     ///< [K, D] CV_64F
  const cv::Mat& variances() const { return vars_; }  ///< [K, D] CV_64F
  const std::vector<double>& weights() const { return weights_; }

  /// Builds an encoder from given mixture parameters (no PCA); for tests.
  static FisherEncoder from_gmm(cv::Mat means, cv::Mat variances, std::vector<double> weights);

 private:
  cv::Mat pca_mean_, pca_axes_;  ///< empty = no PCA
  cv::Mat means_, vars_;
  std::vector<double> weights_;
};

}  // namespace episodic::eval

// episodic/memory/pca.h — PCA as a transform before a latent index.
//
// Usage:
//   episodic::Matrix x(n, 2000);                     // one latent per row
//   ... fill x.row(i) ...
//   episodic::Pca plain = episodic::Pca::fit(x, 50);
//   episodic::Pca paper = episodic::Pca::fit_class_mean(x, labels, 200);
//   episodic::Matrix z = paper.transform(x);          // [n, paper.components()]
//   std::vector<float> zq = paper.transform(query);   // one vector
//   std::string blob = paper.serialize();             // stored with a memory
//   episodic::Pca again = episodic::Pca::deserialize(blob, "memory.db");
//
// Two fits:
// * fit(): plain PCA on all rows (centred on their mean).
// * fit_class_mean(): the paper's trick (Rothfuss et al. 2018, Sec. IV-B):
//   PCA fitted on the C class-mean vectors only (centred on the mean of the
//   class means). Those C points span at most C-1 dimensions, so the number of
//   components is capped at min(k, C-1, dim).
// For the retrieval protocol, fit on the memory split only, never on queries.
//
// transform(x) = (x - mean) · axesᵀ. Axes are orthonormal, ordered by
// decreasing explained variance; each axis' sign is fixed so that its
// largest-magnitude coordinate is positive (deterministic across runs).
// No whitening. Torch-free (Eigen inside, double precision for the fit).
// Thread-safety: a fitted Pca is immutable; transform() may run concurrently.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace episodic {

/// A small dense row-major float matrix: `rows` vectors of `cols` floats.
struct Matrix {
  int64_t rows = 0;
  int64_t cols = 0;
  std::vector<float> data;  ///< size rows*cols, row-major

  Matrix() = default;
  Matrix(int64_t r, int64_t c) : rows(r), cols(c), data(static_cast<size_t>(r * c), 0.0f) {}
  float* row(int64_t i) { return data.data() + i * cols; }
  const float* row(int64_t i) const { return data.data() + i * cols; }
  float& at(int64_t i, int64_t j) { return data[static_cast<size_t>(i * cols + j)]; }
  float at(int64_t i, int64_t j) const { return data[static_cast<size_t>(i * cols + j)]; }
};

class Pca {
 public:
  Pca() = default;

  /// Plain PCA on the rows of x ([n, d], n >= 2). Components are capped at
  /// min(k, n-1, d). Throws Error for k < 1 or fewer than 2 rows.
  static Pca fit(const Matrix& x, int64_t k);

  /// PCA on the class means. labels[i] is the class of row i (any int, one per
  /// row; rows with label < 0 are ignored). Needs >= 2 classes; components are
  /// capped at min(k, classes-1, d). Throws Error naming what is missing.
  static Pca fit_class_mean(const Matrix& x, const std::vector<int>& labels, int64_t k);

  int64_t input_dim() const { return static_cast<int64_t>(mean_.size()); }
  int64_t components() const { return axes_.rows; }
  /// "pca" or "class-mean".
  const std::string& kind() const { return kind_; }
  /// Number of classes (class-mean) or rows (plain) the fit used.
  int64_t fitted_on() const { return fitted_on_; }

  /// [d] centring vector.
  const std::vector<float>& mean() const { return mean_; }
  /// [components, d] orthonormal principal axes.
  const Matrix& axes() const { return axes_; }
  /// [components] variance along each axis (of the fitted points, 1/(n-1)).
  const std::vector<double>& explained_variance() const { return variance_; }

  /// x: [n, input_dim] → [n, components]. Throws Error on a dimension mismatch.
  Matrix transform(const Matrix& x) const;
  /// v: [input_dim] → [components].
  std::vector<float> transform(const std::vector<float>& v) const;

  /// Self-describing binary form (magic, version, kind, sizes, data).
  std::string serialize() const;
  /// Inverse of serialize(); `context` (a file or record name) goes into the
  /// error for truncated or foreign bytes.
  static Pca deserialize(const std::string& bytes, const std::string& context);

 private:
  static Pca fit_points(const Matrix& points, int64_t k, std::string kind);

  std::string kind_;
  int64_t fitted_on_ = 0;
  std::vector<float> mean_;
  Matrix axes_;
  std::vector<double> variance_;
};

}  // namespace episodic

#include "memory/pca.h"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>

#include "util/error.h"

namespace episodic {
namespace {

using MatD = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
constexpr char kMagic[8] = {'E', 'P', 'I', 'P', 'C', 'A', '0', '1'};
constexpr uint32_t kVersion = 1;

template <typename T>
void put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}

struct Reader {
  const std::string& bytes;
  const std::string& context;
  size_t pos = 0;
  void take(void* dst, size_t n) {
    if (pos + n > bytes.size())
      throw Error(context + ": PCA transform is truncated (" + std::to_string(bytes.size()) +
                  " bytes, needs at least " + std::to_string(pos + n) + ")");
    std::memcpy(dst, bytes.data() + pos, n);
    pos += n;
  }
  template <typename T>
  T get() {
    T v;
    take(&v, sizeof(T));
    return v;
  }
};

}  // namespace

Pca Pca::fit_points(const Matrix& points, int64_t k, std::string kind) {
  const int64_t m = points.rows, d = points.cols;
  EPISODIC_CHECK(m >= 2 && d >= 1, "PCA needs >= 2 points, got " << m);
  Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> xf(
      points.data.data(), m, d);
  MatD x = xf.cast<double>();
  Eigen::RowVectorXd mu = x.colwise().mean();
  x.rowwise() -= mu;

  // Eigen-decompose the smaller of the Gram (m×m) and covariance (d×d) matrices.
  Eigen::VectorXd lambda;  // ascending
  MatD axes_all;           // [d, r] columns = axes, matching lambda
  if (m <= d) {
    MatD gram = x * x.transpose();
    Eigen::SelfAdjointEigenSolver<MatD> es(gram);
    EPISODIC_CHECK(es.info() == Eigen::Success, "PCA eigen-decomposition failed");
    lambda = es.eigenvalues();
    axes_all = x.transpose() * es.eigenvectors();  // [d, m], column norms sqrt(lambda)
    for (int64_t j = 0; j < m; ++j) {
      double nrm = axes_all.col(j).norm();
      if (nrm > 0) axes_all.col(j) /= nrm;
    }
  } else {
    MatD cov = x.transpose() * x;
    Eigen::SelfAdjointEigenSolver<MatD> es(cov);
    EPISODIC_CHECK(es.info() == Eigen::Success, "PCA eigen-decomposition failed");
    lambda = es.eigenvalues();
    axes_all = es.eigenvectors();
  }
  const int64_t r = lambda.size();
  const double lmax = std::max(lambda(r - 1), 0.0);
  // Rank: the number of eigenvalues above round-off of the largest one.
  int64_t rank = 0;
  for (int64_t j = 0; j < r; ++j)
    if (lambda(j) > lmax * 1e-10 && lambda(j) > 0) ++rank;
  const int64_t kk = std::min<int64_t>({k, m - 1, d, rank});
  EPISODIC_CHECK(kk >= 1, "PCA: the points do not vary (rank 0)");

  Pca p;
  p.kind_ = std::move(kind);
  p.fitted_on_ = m;
  p.mean_.resize(static_cast<size_t>(d));
  for (int64_t j = 0; j < d; ++j) p.mean_[j] = static_cast<float>(mu(j));
  p.axes_ = Matrix(kk, d);
  p.variance_.resize(static_cast<size_t>(kk));
  for (int64_t c = 0; c < kk; ++c) {
    const int64_t j = r - 1 - c;  // descending
    Eigen::VectorXd a = axes_all.col(j);
    Eigen::Index imax = 0;
    a.cwiseAbs().maxCoeff(&imax);
    if (a(imax) < 0) a = -a;
    for (int64_t t = 0; t < d; ++t) p.axes_.at(c, t) = static_cast<float>(a(t));
    p.variance_[c] = lambda(j) / static_cast<double>(m - 1);
  }
  return p;
}

Pca Pca::fit(const Matrix& x, int64_t k) {
  if (k < 1) throw Error("PCA: components must be >= 1, got " + std::to_string(k));
  if (x.rows < 2) throw Error("PCA: needs at least 2 vectors to fit, got " + std::to_string(x.rows));
  return fit_points(x, k, "pca");
}

Pca Pca::fit_class_mean(const Matrix& x, const std::vector<int>& labels, int64_t k) {
  if (k < 1) throw Error("class-mean PCA: components must be >= 1, got " + std::to_string(k));
  EPISODIC_CHECK(static_cast<int64_t>(labels.size()) == x.rows,
                 "labels " << labels.size() << " for " << x.rows << " rows");
  std::map<int, std::pair<std::vector<double>, int64_t>> sums;
  for (int64_t i = 0; i < x.rows; ++i) {
    if (labels[i] < 0) continue;
    auto& s = sums[labels[i]];
    if (s.first.empty()) s.first.assign(static_cast<size_t>(x.cols), 0.0);
    const float* v = x.row(i);
    for (int64_t j = 0; j < x.cols; ++j) s.first[j] += v[j];
    ++s.second;
  }
  if (sums.size() < 2)
    throw Error("class-mean PCA needs labelled vectors of at least 2 classes, found " +
                std::to_string(sums.size()));
  Matrix means(static_cast<int64_t>(sums.size()), x.cols);
  int64_t c = 0;
  for (const auto& [label, s] : sums) {
    for (int64_t j = 0; j < x.cols; ++j)
      means.at(c, j) = static_cast<float>(s.first[j] / static_cast<double>(s.second));
    ++c;
  }
  return fit_points(means, k, "class-mean");
}

Matrix Pca::transform(const Matrix& x) const {
  if (x.cols != input_dim())
    throw Error("PCA transform: vectors have " + std::to_string(x.cols) + " values, the transform expects " +
                std::to_string(input_dim()));
  using MatF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::Map<const MatF> xm(x.data.data(), x.rows, x.cols);
  Eigen::Map<const MatF> am(axes_.data.data(), axes_.rows, axes_.cols);
  Eigen::Map<const Eigen::RowVectorXf> mu(mean_.data(), input_dim());
  Matrix out(x.rows, components());
  Eigen::Map<MatF> om(out.data.data(), out.rows, out.cols);
  om.noalias() = (xm.rowwise() - mu) * am.transpose();
  return out;
}

std::vector<float> Pca::transform(const std::vector<float>& v) const {
  Matrix m(1, static_cast<int64_t>(v.size()));
  m.data = v;
  return transform(m).data;
}

std::string Pca::serialize() const {
  std::string out(kMagic, sizeof(kMagic));
  put(out, kVersion);
  const uint32_t kind_len = static_cast<uint32_t>(kind_.size());
  put(out, kind_len);
  out += kind_;
  put(out, fitted_on_);
  put(out, input_dim());
  put(out, components());
  out.append(reinterpret_cast<const char*>(mean_.data()), mean_.size() * sizeof(float));
  out.append(reinterpret_cast<const char*>(axes_.data.data()), axes_.data.size() * sizeof(float));
  out.append(reinterpret_cast<const char*>(variance_.data()), variance_.size() * sizeof(double));
  return out;
}

Pca Pca::deserialize(const std::string& bytes, const std::string& context) {
  Reader r{bytes, context};
  char magic[8];
  r.take(magic, sizeof(magic));
  if (std::memcmp(magic, kMagic, sizeof(kMagic)) != 0)
    throw Error(context + ": not a PCA transform (bad magic)");
  const auto version = r.get<uint32_t>();
  if (version != kVersion)
    throw Error(context + ": PCA transform version " + std::to_string(version) + ", expected " +
                std::to_string(kVersion));
  const auto kind_len = r.get<uint32_t>();
  if (kind_len > 64) throw Error(context + ": PCA transform has a corrupt header");
  Pca p;
  p.kind_.resize(kind_len);
  r.take(p.kind_.data(), kind_len);
  p.fitted_on_ = r.get<int64_t>();
  const auto d = r.get<int64_t>();
  const auto k = r.get<int64_t>();
  if (d < 1 || k < 1 || k > d || d > (1 << 24))
    throw Error(context + ": PCA transform has a corrupt header (dim " + std::to_string(d) + ", components " +
                std::to_string(k) + ")");
  p.mean_.resize(static_cast<size_t>(d));
  r.take(p.mean_.data(), p.mean_.size() * sizeof(float));
  p.axes_ = Matrix(k, d);
  r.take(p.axes_.data.data(), p.axes_.data.size() * sizeof(float));
  p.variance_.resize(static_cast<size_t>(k));
  r.take(p.variance_.data(), p.variance_.size() * sizeof(double));
  if (r.pos != bytes.size())
    throw Error(context + ": PCA transform has " + std::to_string(bytes.size() - r.pos) + " trailing bytes");
  return p;
}

}  // namespace episodic

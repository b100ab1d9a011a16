// PCA against an independent NumPy reference and a hand-made case.
#include "memory/pca.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include "util/npy.h"
#include "testing/python.h"
#include "testing/temp_dir.h"
#include "util/error.h"

namespace episodic {
namespace {

using testing::TempDir;

// Correlated Gaussian data: x = z · B with a random mixing matrix B.
Matrix correlated(int64_t n, int64_t d, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g;
  Matrix b(d, d);
  for (auto& v : b.data) v = g(rng);
  Matrix x(n, d);
  for (int64_t i = 0; i < n; ++i) {
    std::vector<float> z(d);
    for (int64_t j = 0; j < d; ++j) z[j] = g(rng) * (1.0f + 3.0f * (d - j) / d) + 0.5f;
    for (int64_t c = 0; c < d; ++c) {
      float s = 0;
      for (int64_t j = 0; j < d; ++j) s += z[j] * b.at(j, c);
      x.at(i, c) = s;
    }
  }
  return x;
}

// NumPy reference: mean, variances, axes (sign: largest |coordinate| > 0).
const char* kPcaScript = R"py(
import numpy as np
x = np.load("x.npy").astype(np.float64)
k = int(open("k.txt").read())
labels = np.load("labels.npy")[:, 0].astype(int) if __import__("os").path.exists("labels.npy") else None
if labels is not None:
    x = np.stack([x[labels == c].mean(axis=0) for c in sorted(set(labels.tolist()))])
mu = x.mean(axis=0)
u, s, vt = np.linalg.svd(x - mu, full_matrices=False)
k = min(k, x.shape[0] - 1, x.shape[1])
axes = vt[:k]
for i in range(k):
    if axes[i, np.argmax(np.abs(axes[i]))] < 0: axes[i] = -axes[i]
var = s[:k] ** 2 / (x.shape[0] - 1)
print(k)
print(" ".join(repr(v) for v in mu))
print(" ".join(repr(v) for v in var))
print(" ".join(repr(v) for v in axes.ravel()))
)py";

struct Reference {
  int64_t k;
  std::vector<double> mean, var, axes;
};

Reference numpy_pca(const std::string& py, const TempDir& dir, const Matrix& x, int64_t k,
                    const std::vector<int>* labels) {
  write_npy(dir / "x.npy", x.data.data(), x.rows, x.cols);
  std::ofstream(dir / "k.txt") << k;
  if (labels) {
    std::vector<float> l(labels->begin(), labels->end());
    write_npy(dir / "labels.npy", l.data(), x.rows, 1);
  }
  std::istringstream out(testing::run_python(py, kPcaScript, dir.path));
  Reference r;
  std::string line;
  std::getline(out, line);
  r.k = std::stoll(line);
  std::getline(out, line);
  r.mean = testing::parse_numbers(line);
  std::getline(out, line);
  r.var = testing::parse_numbers(line);
  std::getline(out, line);
  r.axes = testing::parse_numbers(line);
  return r;
}

void expect_matches(const Pca& p, const Reference& r, int64_t d) {
  ASSERT_EQ(p.components(), r.k);
  ASSERT_EQ(p.input_dim(), d);
  for (int64_t j = 0; j < d; ++j) EXPECT_NEAR(p.mean()[j], r.mean[j], 1e-4 * (1 + std::abs(r.mean[j])));
  for (int64_t c = 0; c < r.k; ++c) {
    EXPECT_NEAR(p.explained_variance()[c], r.var[c], 1e-4 * r.var[c]) << "component " << c;
    for (int64_t j = 0; j < d; ++j)
      EXPECT_NEAR(p.axes().at(c, j), r.axes[c * d + j], 2e-4) << "component " << c << " coord " << j;
  }
}

TEST(Pca, PlainMatchesNumpyCovariancePath) {
  auto py = testing::find_python({"numpy"});
  ASSERT_TRUE(py)
      << "no Python with NumPy (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-numpy";
  TempDir dir;
  Matrix x = correlated(80, 12, 1);  // n > d: covariance path
  Pca p = Pca::fit(x, 5);
  expect_matches(p, numpy_pca(*py, dir, x, 5, nullptr), 12);
}

TEST(Pca, PlainMatchesNumpyGramPath) {
  auto py = testing::find_python({"numpy"});
  ASSERT_TRUE(py)
      << "no Python with NumPy (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-numpy";
  TempDir dir;
  Matrix x = correlated(9, 40, 2);  // n < d: Gram path; capped at n-1 = 8
  Pca p = Pca::fit(x, 20);
  EXPECT_EQ(p.components(), 8);
  expect_matches(p, numpy_pca(*py, dir, x, 20, nullptr), 40);
}

TEST(Pca, ClassMeanMatchesNumpyAndIsCappedAtClassesMinusOne) {
  auto py = testing::find_python({"numpy"});
  ASSERT_TRUE(py)
      << "no Python with NumPy (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-numpy";
  TempDir dir;
  const int classes = 6;
  Matrix x = correlated(60, 30, 3);
  std::vector<int> labels(60);
  for (int i = 0; i < 60; ++i) labels[i] = (i * 7) % classes;
  for (int i = 0; i < 60; ++i)  // separate the classes a little
    x.at(i, labels[i]) += 4.0f;
  Pca p = Pca::fit_class_mean(x, labels, 200);
  EXPECT_EQ(p.kind(), "class-mean");
  EXPECT_EQ(p.components(), classes - 1);
  EXPECT_EQ(p.fitted_on(), classes);
  expect_matches(p, numpy_pca(*py, dir, x, 200, &labels), 30);
}

TEST(Pca, HandMadeAxesAndTransform) {
  // Points on two known orthogonal axes u = (1,1,0)/√2 (spread 3) and
  // v = (0,0,1) (spread 1), centred at c = (1,2,3).
  const float s = 1.0f / std::sqrt(2.0f);
  const std::vector<std::array<float, 3>> offsets = {
      {3 * s, 3 * s, 0}, {-3 * s, -3 * s, 0}, {0, 0, 1}, {0, 0, -1}};
  Matrix x(4, 3);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 3; ++j) x.at(i, j) = std::array<float, 3>{1, 2, 3}[j] + offsets[i][j];
  Pca p = Pca::fit(x, 3);
  ASSERT_EQ(p.components(), 2);  // rank 2: the third direction has no variance
  EXPECT_NEAR(p.explained_variance()[0], 18.0 / 3.0, 1e-5);
  EXPECT_NEAR(p.explained_variance()[1], 2.0 / 3.0, 1e-5);
  EXPECT_NEAR(p.axes().at(0, 0), s, 1e-5);
  EXPECT_NEAR(p.axes().at(0, 1), s, 1e-5);
  EXPECT_NEAR(p.axes().at(0, 2), 0, 1e-5);
  EXPECT_NEAR(p.axes().at(1, 2), 1, 1e-5);
  Matrix z = p.transform(x);
  EXPECT_NEAR(z.at(0, 0), 3, 1e-5);
  EXPECT_NEAR(z.at(1, 0), -3, 1e-5);
  EXPECT_NEAR(z.at(2, 1), 1, 1e-5);
  EXPECT_NEAR(z.at(3, 1), -1, 1e-5);
  EXPECT_NEAR(z.at(2, 0), 0, 1e-5);
  std::vector<float> one = p.transform(std::vector<float>{1 + 3 * s, 2 + 3 * s, 3});
  EXPECT_NEAR(one[0], 3, 1e-5);
}

TEST(Pca, SerializeRoundTripAndCorruptBytes) {
  Matrix x = correlated(20, 6, 4);
  Pca p = Pca::fit(x, 3);
  const std::string bytes = p.serialize();
  Pca q = Pca::deserialize(bytes, "test");
  EXPECT_EQ(q.kind(), "pca");
  EXPECT_EQ(q.components(), 3);
  EXPECT_EQ(q.transform(x).data, p.transform(x).data);
  EXPECT_THROW(Pca::deserialize(bytes.substr(0, bytes.size() - 5), "test"), Error);
  std::string foreign = bytes;
  foreign[0] = 'X';
  EXPECT_THROW(Pca::deserialize(foreign, "test"), Error);
  EXPECT_THROW(Pca::deserialize(bytes + "junk", "test"), Error);
}

TEST(Pca, BadInputThrows) {
  Matrix x = correlated(20, 6, 5);
  EXPECT_THROW(Pca::fit(x, 0), Error);
  EXPECT_THROW(Pca::fit(Matrix(1, 6), 2), Error);
  std::vector<int> one_class(20, 0);
  EXPECT_THROW(Pca::fit_class_mean(x, one_class, 2), Error);
  Pca p = Pca::fit(x, 2);
  EXPECT_THROW(p.transform(Matrix(2, 5)), Error);
}

}  // namespace
}  // namespace episodic

// Baseline descriptors: sizes, hand-computed Fisher vectors, interest points
// where motion is, and the whole set run through the protocol.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "eval/descriptor_baselines.h"
#include "eval/fisher.h"
#include "eval/pixel_baselines.h"
#include "eval/sift_features.h"
#include "eval/stip_features.h"
#include "eval/test_clips.h"
#include "util/error.h"

using namespace episodic::eval;
using episodic::Clip;

namespace {
Clip constant_clip(int frames, int size, uint8_t v) {
  Clip c;
  c.frames = frames;
  c.height = c.width = size;
  c.rgb.assign(static_cast<size_t>(frames) * size * size * 3, v);
  return c;
}
}  // namespace

TEST(PixelBaselines, SizesAndValues) {
  Clip c = constant_clip(10, 32, 51);  // 51/255 = 0.2
  PixelOptions opt;
  opt.size = 8;
  auto concat = pixel_descriptor(c, PixelDescriptor::kConcat, opt);
  auto mean = pixel_descriptor(c, PixelDescriptor::kMeanFrame, opt);
  auto diff = pixel_descriptor(c, PixelDescriptor::kDifferences, opt);
  EXPECT_EQ(concat.size(), 5u * 8 * 8 * 3);
  EXPECT_EQ(mean.size(), 8u * 8 * 3);
  EXPECT_EQ(diff.size(), 4u * 8 * 8 * 3);
  for (float v : mean) EXPECT_NEAR(v, 0.2f, 1e-6);
  for (float v : diff) EXPECT_EQ(v, 0.0f);
  // Only the input frames count: a change in frame 7 changes nothing.
  std::fill(c.frame(7), c.frame(7) + c.frame_bytes(), uint8_t{255});
  EXPECT_EQ(pixel_descriptor(c, PixelDescriptor::kConcat, opt), concat);
  // A change in frame 1 shows in the first two differences with opposite signs.
  std::fill(c.frame(1), c.frame(1) + c.frame_bytes(), uint8_t{102});
  diff = pixel_descriptor(c, PixelDescriptor::kDifferences, opt);
  EXPECT_NEAR(diff[0], 0.2f, 1e-6);
  EXPECT_NEAR(diff[8 * 8 * 3], -0.2f, 1e-6);
  EXPECT_THROW(pixel_descriptor(constant_clip(3, 8, 0), PixelDescriptor::kConcat, opt), episodic::Error);
}

TEST(PixelBaselines, StandardisedDifferencesIgnoreExposureDrift) {
  // A textured frame whose exposure rises over the clip: the plain
  // differences see the drift everywhere, the standardised ones nothing.
  Clip c = constant_clip(5, 16, 0);
  for (int t = 0; t < 5; ++t)
    for (size_t i = 0; i < c.frame_bytes(); ++i)
      c.frame(t)[i] = static_cast<uint8_t>((40 + 10 * t) + ((i / 3) % 7) * (8 + 2 * t));
  PixelOptions opt;
  opt.size = 16;
  const auto plain = pixel_descriptor(c, PixelDescriptor::kDifferences, opt);
  const auto norm = pixel_descriptor(c, PixelDescriptor::kNormDifferences, opt);
  ASSERT_EQ(norm.size(), plain.size());
  double plain_max = 0, norm_max = 0;
  for (size_t i = 0; i < plain.size(); ++i) {
    plain_max = std::max(plain_max, std::abs(static_cast<double>(plain[i])));
    norm_max = std::max(norm_max, std::abs(static_cast<double>(norm[i])));
  }
  EXPECT_GT(plain_max, 0.05);
  EXPECT_LT(norm_max, 0.01);
  // What moves still shows: a bright pixel that appears in frame 3.
  c.frame(3)[0] = c.frame(3)[1] = c.frame(3)[2] = 255;
  const auto moved = pixel_descriptor(c, PixelDescriptor::kNormDifferences, opt);
  EXPECT_GT(moved[2 * 16 * 16 * 3], 0.3);
  EXPECT_NE(pixel_descriptor_name(PixelDescriptor::kNormDifferences, opt),
            pixel_descriptor_name(PixelDescriptor::kDifferences, opt));
}

TEST(Fisher, HandComputedSingleGaussian) {
  // One Gaussian N(0, 1) in 2-D, one descriptor x = (1, 2):
  // G_μ = x = (1, 2); G_σ = (x² − 1)/√2 = (0, 3/√2); then sign·√|·| and L2.
  FisherEncoder e = FisherEncoder::from_gmm(cv::Mat1d::zeros(1, 2), cv::Mat1d::ones(1, 2), {1.0});
  cv::Mat1f x = (cv::Mat1f(1, 2) << 1, 2);
  const auto fv = e.encode(x);
  ASSERT_EQ(fv.size(), 4u);
  std::vector<double> raw = {1, 2, 0, 3 / std::sqrt(2.0)};
  double n2 = 0;
  for (double& v : raw) v = std::sqrt(v), n2 += v * v;
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(fv[i], raw[i] / std::sqrt(n2), 1e-6) << i;
  // No local descriptors: the zero vector.
  for (float v : e.encode(cv::Mat1f(0, 2))) EXPECT_EQ(v, 0.0f);
}

TEST(Fisher, FitFindsTwoBlobs) {
  std::mt19937 rng(2);
  std::normal_distribution<float> n01;
  std::vector<cv::Mat> locals;
  for (int c = 0; c < 20; ++c) {
    cv::Mat1f m(30, 3);
    for (int i = 0; i < 30; ++i)
      for (int d = 0; d < 3; ++d) m(i, d) = 0.3f * n01(rng) + (c % 2 ? 5.0f : -5.0f);
    locals.push_back(m);
  }
  FisherOptions opt;
  opt.components = 2;
  opt.descriptor_pca = 0;
  const FisherEncoder e = FisherEncoder::fit(locals, opt);
  ASSERT_EQ(e.components(), 2);
  EXPECT_EQ(e.dim(), 12);
  const double m0 = e.means().at<double>(0, 0), m1 = e.means().at<double>(1, 0);
  EXPECT_NEAR(std::min(m0, m1), -5.0, 0.3);
  EXPECT_NEAR(std::max(m0, m1), 5.0, 0.3);
  EXPECT_NEAR(e.weights()[0] + e.weights()[1], 1.0, 1e-9);
  EXPECT_THROW(FisherEncoder::fit({cv::Mat1f(1, 3)}, opt), episodic::Error);
}

TEST(Fisher, ClipsShiftedTheSameWayEncodeAlike) {
  // Fisher vectors encode how a clip's descriptors deviate from the
  // vocabulary: clips shifted to +1 resemble each other, not clips at −1.
  std::mt19937 rng(4);
  std::normal_distribution<float> n01;
  std::vector<cv::Mat> locals;
  for (int c = 0; c < 10; ++c) {
    cv::Mat1f m(40, 4);
    for (int i = 0; i < 40; ++i)
      for (int d = 0; d < 4; ++d) m(i, d) = 0.5f * n01(rng) + (c % 2 ? 1.0f : -1.0f);
    locals.push_back(m);
  }
  FisherOptions opt;
  opt.components = 1;
  opt.descriptor_pca = 0;
  const FisherEncoder e = FisherEncoder::fit(locals, opt);
  auto a = e.encode(locals[0]), b = e.encode(locals[2]), c = e.encode(locals[1]);
  double ab = 0, ac = 0, aa = 0;
  for (size_t i = 0; i < a.size(); ++i) ab += a[i] * b[i], ac += a[i] * c[i], aa += a[i] * a[i];
  EXPECT_NEAR(aa, 1.0, 1e-5);  // L2-normalised
  EXPECT_GT(ab, 0.5);
  EXPECT_LT(ac, 0.0);
}

TEST(Sift, DetectorAndDenseGrid) {
  auto set = test_clips::moving_squares(2, 1, 48, 4);
  const Clip clip = set.read(0);
  SiftOptions opt;
  cv::Mat d = sift_descriptors(clip, opt);
  EXPECT_EQ(d.cols, 128);
  EXPECT_GT(d.rows, 0);
  opt.dense_step = 8;
  d = sift_descriptors(clip, opt);
  // Grid x, y ∈ {8, 16, 24, 32, 40}: 25 points per frame, 5 frames.
  EXPECT_EQ(d.rows, 5 * 25);
}

TEST(Stip, PointsWhereThingsMoveNoneInAStaticScene) {
  StipOptions opt;
  EXPECT_TRUE(stip_descriptors(constant_clip(10, 32, 80), opt).empty());
  // A static textured scene has corners in space but none in time.
  auto set = test_clips::moving_squares(1, 1, 48, 6);
  Clip still = set.read(0);
  for (int t = 1; t < still.frames; ++t)
    std::copy(still.frame(0), still.frame(0) + still.frame_bytes(), still.frame(t));
  EXPECT_EQ(stip_descriptors(still, opt).rows, 0);
  // A moving square: points, all inside the clip, descriptors with unit-norm parts.
  std::vector<InterestPoint> pts;
  cv::Mat d = stip_descriptors(set.read(0), opt, &pts);
  ASSERT_GT(d.rows, 0);
  EXPECT_EQ(d.cols, kStipHogSize + kStipHofSize);
  EXPECT_EQ(static_cast<int>(pts.size()), d.rows);
  for (const auto& p : pts) {
    EXPECT_GE(p.t, 0);
    EXPECT_LT(p.t, opt.frames_in);
    EXPECT_GT(p.response, 0);
  }
  EXPECT_NEAR(cv::norm(d.row(0).colRange(0, kStipHogSize)), 1.0, 1e-4);
  EXPECT_NEAR(cv::norm(d.row(0).colRange(kStipHogSize, d.cols)), 1.0, 1e-4);
}

TEST(DescriptorBaselines, FoldVocabulariesFittedSideBySideEqualOneByOne) {
  const auto set = test_clips::moving_squares(4, 6, 32, 2);
  BaselineOptions opt;
  opt.names = {"stip-fv"};
  opt.fisher.components = 4;
  opt.fisher.descriptor_pca = 16;
  opt.threads = 2;
  const auto methods = descriptor_baselines(set, opt);
  ASSERT_EQ(methods.size(), 1u);
  ASSERT_TRUE(methods[0].prepare);
  const auto folds = make_folds(static_cast<int64_t>(set.size()), {3, 0.75, 5});
  std::vector<cv::Mat> one_by_one;
  for (size_t f = 0; f < folds.size(); ++f)
    one_by_one.push_back(methods[0].describe(folds[f], static_cast<int>(f)));
  methods[0].prepare(folds);  // all folds' vocabularies at once, on 2 threads
  for (size_t f = 0; f < folds.size(); ++f) {
    const cv::Mat d = methods[0].describe(folds[f], static_cast<int>(f));
    ASSERT_EQ(d.size(), one_by_one[f].size());
    EXPECT_EQ(cv::norm(d, one_by_one[f], cv::NORM_INF), 0.0) << "fold " << f;
  }
  // Folds differ in their memory split, so their vocabularies (and
  // descriptors) differ.
  EXPECT_GT(cv::norm(one_by_one[0], one_by_one[1], cv::NORM_INF), 0.0);
}

TEST(DescriptorBaselines, AllRunThroughTheProtocol) {
  const auto set = test_clips::moving_squares(4, 8, 32, 1);
  BaselineOptions opt;
  opt.pixel.size = 8;
  opt.fisher.components = 4;
  opt.fisher.descriptor_pca = 16;
  opt.threads = 2;
  const auto methods = descriptor_baselines(set, opt);
  ASSERT_EQ(methods.size(), descriptor_baseline_names().size());
  const auto labels = set.labels();
  const auto folds = make_folds(static_cast<int64_t>(labels.size()), {2, 0.75, 3});
  RetrievalOptions ropt;
  ropt.pca_components = 8;
  const ChanceLevel chance = chance_level(labels, folds, ropt);
  for (const auto& m : methods) {
    const auto rows = evaluate_method(m, labels, folds, ropt);
    for (const auto& r : rows) {
      EXPECT_GE(r.precision_first[0].mean, 0.0);
      EXPECT_LE(r.precision_first[0].mean, 1.0);
      EXPECT_GT(r.dim, 0);
      EXPECT_GE(r.seconds, 0.0);
      std::printf("%-34s %-14s dim %5lld  P@1 %.2f  mAP %.2f (chance %.2f)\n", r.method.c_str(),
                  r.variant.c_str(), static_cast<long long>(r.dim), r.precision_first[0].mean, r.map[0].mean,
                  chance.precision_first.mean);
    }
    // Motion direction is what HOF histograms see: STIP Fisher vectors beat chance clearly.
    if (m.name.rfind("STIP", 0) == 0)
      EXPECT_GT(rows[0].precision_first[0].mean, chance.precision_first.mean + 0.25);
  }
  // Each row reports its speed: clips described per second.
  const auto rows = evaluate_method(methods[0], labels, folds, ropt);
  EXPECT_EQ(rows[0].clips, static_cast<int64_t>(labels.size()));
  const auto table = retrieval_table(rows, chance, ropt);
  EXPECT_EQ(table.header[8], "clips/s");
  char want[32];
  std::snprintf(want, sizeof want, "%.1f", labels.size() / rows[0].seconds);
  EXPECT_EQ(table.rows[0][8], want);
  BaselineOptions bad;
  bad.names = {"nope"};
  EXPECT_THROW(descriptor_baselines(set, bad), episodic::Error);
}

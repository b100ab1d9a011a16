// PSNR definition: 10·log10, clipped output, no wrap-around.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "eval/psnr.h"

using namespace episodic;
using namespace episodic::eval;

TEST(Psnr, KnownMse) {
  std::vector<float> out(300, 0.5f), truth(300, 0.6f);
  EXPECT_NEAR(psnr(out.data(), truth.data(), out.size()), 20.0, 1e-4);  // MSE 0.01
  std::vector<float> over(300, 1.7f), one(300, 1.0f);
  EXPECT_TRUE(std::isinf(psnr(over.data(), one.data(), over.size())));  // clipped to 1 → exact
  std::vector<float> neg(300, -0.5f), tenth(300, 0.1f);
  EXPECT_NEAR(psnr(neg.data(), tenth.data(), neg.size()), 20.0, 1e-4);  // clipped to 0: MSE 0.01
}

TEST(Psnr, BytesDoNotWrapAround) {
  std::vector<uint8_t> a(12, 0), b(12, 255);
  EXPECT_NEAR(psnr_u8(a.data(), b.data(), a.size()), 0.0, 1e-12);
  std::vector<uint8_t> c(12, 10), d(12, 20);
  EXPECT_NEAR(psnr_u8(c.data(), d.data(), c.size()), 10.0 * std::log10(255.0 * 255.0 / 100.0), 1e-12);
}

TEST(Psnr, MeanColourFrameAndTable) {
  std::vector<float> f1 = {0, 0.2f, 1, 0, 0.4f, 1}, f2 = {1, 0.2f, 0, 1, 0.4f, 0};  // 1×2 RGB
  const auto m = mean_colour_frame({f1.data(), f2.data()}, 1, 2);
  ASSERT_EQ(m.size(), 6u);
  for (int p = 0; p < 2; ++p) {
    EXPECT_FLOAT_EQ(m[p * 3 + 0], 0.5f);
    EXPECT_FLOAT_EQ(m[p * 3 + 1], 0.3f);
    EXPECT_FLOAT_EQ(m[p * 3 + 2], 0.5f);
  }
  PsnrTable t(2);
  t.add(0, 10);
  t.add(0, 20);
  t.add(1, INFINITY);
  const PsnrCurve c = t.summary();
  EXPECT_DOUBLE_EQ(c.mean[0], 15.0);
  EXPECT_NEAR(c.std[0], std::sqrt(50.0), 1e-12);
  EXPECT_DOUBLE_EQ(c.mean[1], kPsnrCap);
  EXPECT_EQ(c.capped, 1);
  EXPECT_EQ(c.count[1], 1);
}

// Latents and PSNR of a (tiny, untrained) CompositeModel, checked against a
// direct computation on the same tensors.
#include <gtest/gtest.h>

#include <cmath>

#include "eval/model_eval.h"
#include "eval/test_clips.h"
#include "util/error.h"

using namespace episodic;
using namespace episodic::eval;

namespace {
// [T, 3, H, W] float in [0,1] of frames [first, first+n), straight from the bytes.
torch::Tensor frames_of(const Clip& c, int first, int n) {
  torch::Tensor t = torch::empty({n, 3, c.height, c.width});
  for (int f = 0; f < n; ++f)
    for (int y = 0; y < c.height; ++y)
      for (int x = 0; x < c.width; ++x)
        for (int ch = 0; ch < 3; ++ch)
          t[f][ch][y][x] = c.frame(first + f)[(y * c.width + x) * 3 + ch] / 255.0f;
  return t;
}
}  // namespace

TEST(ModelEval, LatentsAndPsnrMatchDirectComputation) {
  torch::manual_seed(1);
  torch::set_num_threads(1);
  CompositeModel model(preset("tiny"));
  model->eval();
  const auto set = test_clips::moving_squares(2, 3, 16, 5);  // the model's 16×16
  ModelEvalOptions opt;
  opt.batch_size = 4;  // two batches, the second partial
  opt.examples = 2;
  int64_t resized = -1;
  const cv::Mat z = encode_latents(model, set, opt, &resized);
  ASSERT_EQ(z.rows, 6);
  ASSERT_EQ(z.cols, model->options().latent_dim());
  EXPECT_EQ(resized, 0);
  torch::NoGradGuard g;
  for (int i : {0, 5}) {
    const torch::Tensor want = model->encode(frames_of(set.read(i), 0, 5).unsqueeze(0))[0];
    for (int d = 0; d < z.cols; ++d)
      EXPECT_NEAR(z.at<float>(i, d), want[d].item<float>(), 1e-5) << i << "," << d;
  }

  const PsnrResult r = evaluate_psnr(model, set, opt);
  EXPECT_EQ(r.clips, 6);
  ASSERT_EQ(r.model.mean.size(), 10u);
  EXPECT_EQ(r.examples.size(), 2u);
  EXPECT_EQ(r.examples[0].output.frames, 10);
  // Clip 0, frame 7 (a predicted frame), by hand.
  std::vector<double> model_db, base_db, copy_db;
  for (size_t i = 0; i < set.size(); ++i) {
    const Clip c = set.read(i);
    const torch::Tensor truth = frames_of(c, 0, 10);
    const torch::Tensor zl = model->encode(truth.narrow(0, 0, 5).unsqueeze(0));
    const torch::Tensor pred = model->decode_prediction(zl)[0].clamp(0, 1);
    const double mse = (pred[2] - truth[7]).pow(2).mean().item<double>();
    model_db.push_back(10 * std::log10(1.0 / mse));
    const torch::Tensor colour = truth.narrow(0, 0, 5).mean({0, 2, 3});  // per channel
    const double bmse = (colour.view({3, 1, 1}) - truth[7]).pow(2).mean().item<double>();
    base_db.push_back(10 * std::log10(1.0 / bmse));
    const double cmse = (truth[4] - truth[7]).pow(2).mean().item<double>();  // the last input frame copied
    copy_db.push_back(10 * std::log10(1.0 / cmse));
  }
  double mm = 0, bm = 0, cm = 0;
  for (size_t i = 0; i < model_db.size(); ++i)
    mm += model_db[i] / model_db.size(), bm += base_db[i] / base_db.size(), cm += copy_db[i] / copy_db.size();
  EXPECT_NEAR(r.model.mean[7], mm, 1e-3);
  EXPECT_NEAR(r.baseline.mean[7], bm, 1e-3);
  ASSERT_EQ(r.copy_last.mean.size(), 5u);  // the predicted positions only
  EXPECT_NEAR(r.copy_last.mean[2], cm, 1e-3);
  EXPECT_GT(r.model.std[7], 0.0);

  // Clips of another size are resized; too short clips are an error naming the clip.
  const auto big = test_clips::moving_squares(1, 2, 24, 6);
  encode_latents(model, big, opt, &resized);
  EXPECT_EQ(resized, 2);
  const auto short_set = test_clips::moving_squares(1, 1, 16, 7, /*frames=*/6);
  EXPECT_THROW(evaluate_psnr(model, short_set, opt), Error);
}

TEST(ModelEval, AModelThatReadsTheLastFrameStartsAsTheCopyLastBaseline) {
  // An untrained decoder with decoder_context "last-frame" emits the last
  // input frame at every position (its residual head starts at zero), so its
  // prediction PSNR equals the copy-last-frame baseline exactly.
  torch::manual_seed(2);
  torch::set_num_threads(1);
  CompositeModel model(preset("tiny").decoder_context("last-frame").context_channels(4));
  model->eval();
  const auto set = test_clips::moving_squares(2, 2, 16, 5);
  ModelEvalOptions opt;
  opt.batch_size = 3;
  const PsnrResult r = evaluate_psnr(model, set, opt);
  ASSERT_EQ(r.copy_last.mean.size(), 5u);
  for (int p = 0; p < 5; ++p) EXPECT_NEAR(r.model.mean[5 + p], r.copy_last.mean[p], 1e-4) << p;
  EXPECT_GT(r.model.mean[4], 90.0);  // the reconstructed last frame is the frame itself (capped PSNR)
}

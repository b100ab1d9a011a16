// Shapes, parameter counts, gradients, determinism, fused = plain, loss, overfit.
#include <gtest/gtest.h>

#include <cmath>

#include "model/composite_loss.h"
#include "model/composite_model.h"
#include "model/fused_ops.h"
#include "model/model_info.h"
#include "util/error.h"

namespace episodic {
namespace {

torch::Tensor random_frames(const ModelOptions& o, int64_t b, int64_t t, uint64_t seed) {
  torch::manual_seed(seed);
  return torch::rand({b, t, o.channels(), o.image_size(), o.image_size()});
}

int64_t count_params(torch::nn::Module& m) {
  int64_t n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}

double max_rel(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>() / std::max(1e-12, b.abs().max().item<double>());
}

TEST(ModelPresets, KnownNamesBuildAndUnknownNameIsAnError) {
  for (const auto& name : preset_names()) {
    ModelOptions o = preset(name);
    EXPECT_EQ(o.name(), name);
    EXPECT_NO_THROW(validate_options(o));
  }
  try {
    preset("nope");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("paper-128"), std::string::npos) << e.what();
  }
  EXPECT_THROW(validate_options(ModelOptions().image_size(100)), Error);
  EXPECT_THROW(validate_options(ModelOptions().stage_kernels({5, 5, 3, 3})), Error);
  EXPECT_THROW(validate_options(ModelOptions().output_activation("tanh")), Error);
}

TEST(ModelPresets, PaperNetworkHasThePapersParameterCount) {
  CompositeModel m(preset("paper-128"));
  const int64_t total = count_params(*m);
  EXPECT_NEAR(static_cast<double>(total), 22.66e6, 0.01 * 22.66e6);
  EXPECT_NEAR(static_cast<double>(count_params(*m->encoder)), 10.13e6, 0.01 * 10.13e6);
  EXPECT_NEAR(static_cast<double>(count_params(*m->decoder_recon)), 6.27e6, 0.01 * 6.27e6);
  EXPECT_EQ(count_params(*m->decoder_recon), count_params(*m->decoder_pred));
}

TEST(ModelPresets, DescribeModelCountsMatchTheBuiltNetwork) {
  std::vector<std::pair<std::string, ModelOptions>> nets;
  for (const auto& name : preset_names()) nets.emplace_back(name, preset(name));
  // The recipes' options change the first and last layers.
  nets.emplace_back(
      "small-32 difference input and output",
      preset("small-32").encoder_input("frames+diff").decoder_output("frames+diff").diff_scale(5.0));
  nets.emplace_back("small-32 coarse path into the top LSTM", preset("small-32")
                                                                  .encoder_input("frames+diff")
                                                                  .decoder_output("frames+diff")
                                                                  .diff_scale(5.0)
                                                                  .coarse_grid(4));
  nets.emplace_back("small-32 colour path", preset("small-32")
                                                .encoder_input("frames+diff")
                                                .decoder_output("frames+diff")
                                                .diff_scale(5.0)
                                                .coarse_grid(4)
                                                .colour_units(64)
                                                .colour_weight(0.3));
  nets.emplace_back(
      "small-32 last-frame decoders",
      preset("small-32").encoder_input("diff").input_norm("frame").decoder_context("last-frame"));
  for (const auto& [name, o] : nets) {
    CompositeModel m(o);
    ModelInfo info = describe_model(o);
    EXPECT_EQ(info.params_encoder, count_params(*m->encoder)) << name;
    EXPECT_EQ(info.params_decoder, count_params(*m->decoder_recon)) << name;
    EXPECT_EQ(info.params_total, count_params(*m)) << name;
    EXPECT_GT(info.flops_train_per_clip, info.flops_forward_per_clip) << name;
  }
  // The paper network's training step is about 111 GFLOP per clip (a profile
  // that also counts element-wise work); the multiply-add count is a bit lower.
  ModelInfo paper = describe_model(preset("paper-128"));
  EXPECT_NEAR(paper.flops_train_per_clip / 1e9, 111.0, 11.0);
}

TEST(CompositeModel, OutputShapesForEveryPreset) {
  for (const auto& name : preset_names()) {
    ModelOptions o = preset(name);
    CompositeModel m(o);
    m->eval();
    torch::NoGradGuard ng;
    const int64_t b = name == "paper-128" ? 1 : 2;
    ModelOutput out = m->forward(random_frames(o, b, o.frames_in(), 1));
    EXPECT_EQ(out.latent.sizes(), (std::vector<int64_t>{b, o.latent_dim()})) << name;
    EXPECT_EQ(out.recon.sizes(),
              (std::vector<int64_t>{b, o.frames_in(), o.channels(), o.image_size(), o.image_size()}))
        << name;
    EXPECT_EQ(out.pred.sizes(),
              (std::vector<int64_t>{b, o.frames_out(), o.channels(), o.image_size(), o.image_size()}))
        << name;
    EXPECT_GE(out.recon.min().item<float>(), 0.0f);
    EXPECT_LE(out.recon.max().item<float>(), 1.0f);
  }
}

TEST(CompositeModel, FramesPlusDiffEncoderReadsFramesAndTheirDifferences) {
  ModelOptions o = preset("tiny").encoder_input("frames+diff");
  EXPECT_EQ(o.encoder_channels(), 2 * o.channels());
  CompositeModel m(o);
  m->eval();
  // The first convolution reads 2C channels.
  EXPECT_EQ(m->encoder->named_parameters().find("down0.weight")->size(1), 2 * o.channels());
  torch::Tensor x = random_frames(o, 2, o.frames_in(), 3);
  // encode() builds [x_t, x_t - x_{t-1}] itself (zero difference for t = 0).
  torch::Tensor d = torch::zeros_like(x);
  for (int64_t t = 1; t < o.frames_in(); ++t) d.select(1, t).copy_(x.select(1, t) - x.select(1, t - 1));
  torch::NoGradGuard ng;
  torch::Tensor want = m->encoder->forward(torch::cat({x, d}, 2));
  EXPECT_TRUE(torch::equal(m->encode(x), want));
  // A still scene (the same frame repeated) has all-zero differences: its
  // latent is that of the frames with zero difference channels.
  torch::Tensor still = x.narrow(1, 0, 1).expand_as(x).contiguous();
  EXPECT_TRUE(
      torch::equal(m->encode(still), m->encoder->forward(torch::cat({still, torch::zeros_like(still)}, 2))));
  // Gradients flow through the difference channels as well.
  torch::GradMode::set_enabled(true);
  m->train();
  torch::Tensor xg = x.clone().requires_grad_(true);
  m->encode(xg).sum().backward();
  EXPECT_TRUE(xg.grad().defined());
  EXPECT_THROW(CompositeModel(preset("tiny").encoder_input("flow")), Error);
}

TEST(CompositeModel, DiffEncoderMotionStateIgnoresTheStaticSceneAndTheColourPathSeesIt) {
  // encoder_input "diff" with the coarse colour path: the stack reads only
  // the differences, the colour LSTM the frames' cell means.
  const ModelOptions o = preset("tiny").encoder_input("diff").coarse_grid(4).colour_units(5);
  EXPECT_EQ(o.encoder_channels(), o.channels());
  EXPECT_EQ(o.coarse_channels(), o.channels());
  torch::manual_seed(4);
  CompositeModel m(o);
  m->eval();
  EXPECT_EQ(m->encoder->named_parameters().find("down0.weight")->size(1), o.channels());
  {
    // The colour LSTM reads relu(cells): with a zero bias, a draw of the
    // weights whose every unit is negative on these positive frames would
    // hide the colours from the test (the draw depends on the CPU's random
    // kernels). A positive bias keeps every unit open.
    torch::NoGradGuard ng;
    m->encoder->named_parameters().find("coarse.bias")->fill_(1.0);
  }
  torch::Tensor x = random_frames(o, 2, o.frames_in(), 5) * 0.5;
  // The same motion in front of another static scene: every frame gets the
  // same still pattern added, so every difference is unchanged.
  torch::manual_seed(6);
  const torch::Tensor scene = torch::rand({2, 1, o.channels(), o.image_size(), o.image_size()}) * 0.5;
  torch::NoGradGuard ng;
  const torch::Tensor a = m->encode(x), b = m->encode(x + scene);
  const int64_t motion = 2 * o.fc_units();
  EXPECT_LT((a.narrow(1, 0, motion) - b.narrow(1, 0, motion)).abs().max().item<double>(), 1e-5);
  EXPECT_GT((a.narrow(1, motion, a.size(1) - motion) - b.narrow(1, motion, b.size(1) - motion))
                .abs()
                .max()
                .item<double>(),
            1e-3);
  // A frames+diff encoder's motion state does change with the scene.
  CompositeModel both(preset("tiny").encoder_input("frames+diff"));
  both->eval();
  EXPECT_GT((both->encode(x) - both->encode(x + scene)).abs().max().item<double>(), 1e-3);
  // Its training step runs (gradients reach the stack and the colour path).
  torch::GradMode::set_enabled(true);
  m->train();
  torch::Tensor xg = x.clone().requires_grad_(true);
  m->forward(xg).latent.sum().backward();
  EXPECT_TRUE(xg.grad().defined());
  EXPECT_TRUE(m->encoder->named_parameters().find("down0.weight")->grad().defined());
  EXPECT_TRUE(m->encoder->named_parameters().find("coarse.weight")->grad().defined());
}

TEST(CompositeModel, BatchNormalisedDecoderInputLeavesTheLatentAsItIs) {
  ModelOptions o = preset("tiny").decoder_input_norm("batch");
  CompositeModel m(o);
  CompositeModel plain(preset("tiny"));
  // Same weights in encoder and decoders: the latents agree, the decoders differ.
  {
    torch::NoGradGuard ng;
    auto dst = m->named_parameters();
    for (const auto& p : plain->named_parameters()) dst[p.key()].copy_(p.value());
  }
  torch::Tensor x = random_frames(o, 4, o.frames_in(), 9);
  m->train();
  ModelOutput out = m->forward(x);  // updates the running statistics
  m->eval();
  plain->eval();
  torch::NoGradGuard ng;
  torch::Tensor z = m->encode(x);
  EXPECT_TRUE(torch::equal(z, plain->encode(x)));
  // Eval mode standardises with the running averages, in forward() and when
  // decoding a stored latent alike.
  ModelOutput e = m->forward(x);
  EXPECT_TRUE(torch::equal(e.recon, m->decode_reconstruction(z)));
  EXPECT_TRUE(torch::equal(e.pred, m->decode_prediction(z)));
  const auto& bn = m->latent_norm;
  torch::Tensor want = (z - bn->running_mean) / torch::sqrt(bn->running_var + 1e-5);
  EXPECT_LT(max_rel(e.recon, plain->decode_reconstruction(want)), 1e-4)
      << "max abs diff " << (e.recon - plain->decode_reconstruction(want)).abs().max().item<double>();
  EXPECT_FALSE(torch::allclose(bn->running_mean, torch::zeros_like(bn->running_mean)));
  // One clip cannot be standardised in training.
  m->train();
  torch::GradMode::set_enabled(true);
  EXPECT_THROW(m->forward(x.narrow(0, 0, 1)), Error);
  EXPECT_THROW(CompositeModel(preset("tiny").decoder_input_norm("layer")), Error);
}

TEST(CompositeModel, TemporalDifferencesAreScaledFrameToFrameChanges) {
  torch::Tensor x = torch::rand({2, 4, 3, 5, 5});
  torch::Tensor prev = torch::rand({2, 3, 5, 5});
  torch::Tensor d = temporal_differences(x, {}, 2.5);
  ASSERT_EQ(d.sizes(), x.sizes());
  EXPECT_TRUE(torch::equal(d.select(1, 0), torch::zeros_like(x.select(1, 0))));
  for (int64_t t = 1; t < 4; ++t)
    EXPECT_TRUE(torch::allclose(d.select(1, t), 2.5 * (x.select(1, t) - x.select(1, t - 1))));
  torch::Tensor dp = temporal_differences(x, prev, 1.0);
  EXPECT_TRUE(torch::allclose(dp.select(1, 0), x.select(1, 0) - prev));
  EXPECT_TRUE(torch::equal(dp.narrow(1, 1, 3), temporal_differences(x, {}, 1.0).narrow(1, 1, 3)));
}

TEST(CompositeModel, FramesPlusDiffDecodersEmitFramesAndDifferences) {
  ModelOptions o = preset("tiny").decoder_output("frames+diff").diff_scale(4.0);
  EXPECT_EQ(o.decoder_channels(), 2 * o.channels());
  CompositeModel m(o);
  EXPECT_EQ(m->decoder_recon->named_parameters().find("out.weight")->size(1), 2 * o.channels());
  torch::Tensor x = random_frames(o, 3, o.frames_in(), 11);
  m->eval();
  torch::NoGradGuard ng;
  ModelOutput out = m->forward(x);
  ASSERT_EQ(out.recon.sizes(), x.sizes());
  ASSERT_EQ(out.pred.sizes(), random_frames(o, 3, o.frames_out(), 1).sizes());
  ASSERT_TRUE(out.recon_diff.defined() && out.pred_diff.defined());
  EXPECT_EQ(out.recon_diff.sizes(), out.recon.sizes());
  EXPECT_EQ(out.pred_diff.sizes(), out.pred.sizes());
  EXPECT_EQ(out.diff_scale, 4.0);
  // Frames through the sigmoid, differences linear (signed, not squashed).
  EXPECT_GE(out.recon.min().item<float>(), 0.0f);
  EXPECT_LE(out.recon.max().item<float>(), 1.0f);
  EXPECT_LT(out.recon_diff.min().item<float>(), 0.0f);
  // The frames of a decoded stored latent are those of forward().
  torch::Tensor z = m->encode(x);
  EXPECT_TRUE(torch::equal(m->decode_reconstruction(z), out.recon));
  EXPECT_TRUE(torch::equal(m->decode_prediction(z), out.pred));
  torch::Tensor all = m->decoder_recon->forward(z, o.frames_in());
  EXPECT_TRUE(torch::equal(all.narrow(2, o.channels(), o.channels()), out.recon_diff));
  // The paper's decoders emit frames only.
  CompositeModel plain(preset("tiny"));
  plain->eval();
  EXPECT_FALSE(plain->forward(x).recon_diff.defined());
  EXPECT_THROW(CompositeModel(preset("tiny").decoder_output("masks")), Error);
  EXPECT_THROW(CompositeModel(preset("tiny").diff_scale(0.0)), Error);
  EXPECT_THROW(CompositeModel(preset("tiny").diff_scale(std::nan(""))), Error);
}

TEST(CompositeModel, CoarseColourPathLetsTheLatentSeeBrightness) {
  // The paper's encoder: a bias-free first convolution and a per-sample layer
  // norm, so frames at half the brightness give the same latent.
  torch::Tensor x = random_frames(preset("tiny"), 2, 5, 31);
  torch::NoGradGuard ng;
  CompositeModel paper(preset("tiny"));
  paper->eval();
  EXPECT_TRUE(torch::allclose(paper->encode(x), paper->encode(0.5 * x), 1e-4, 1e-5));
  ModelOptions o = preset("tiny").coarse_grid(4);
  CompositeModel m(o);
  m->eval();
  EXPECT_GT((m->encode(x) - m->encode(0.5 * x)).abs().max().item<double>(), 1e-2);
  EXPECT_EQ(m->encoder->named_parameters().find("coarse.weight")->sizes(),
            (std::vector<int64_t>{o.fc_units(), o.channels() * 16}));
  EXPECT_THROW(CompositeModel(preset("tiny").coarse_grid(3)), Error);  // 16 is not a multiple of 3
  EXPECT_THROW(CompositeModel(preset("tiny").coarse_grid(-1)), Error);
}

TEST(CompositeModel, ColourStateIsAWeightedPartOfTheLatentThatTheMotionStackNeverSees) {
  const ModelOptions o = preset("tiny").coarse_grid(4).colour_units(6);
  const int64_t m = 2 * o.fc_units(), n = o.colour_units();
  ASSERT_EQ(o.latent_dim(), m + 2 * n);
  torch::Tensor x = random_frames(o, 3, 5, 61);
  torch::NoGradGuard ng;
  CompositeModel a(o);
  CompositeModel b(ModelOptions(o).colour_weight(0.25));  // the same weights, a smaller matching weight
  for (auto& kv : a->named_parameters()) b->named_parameters()[kv.key()].copy_(kv.value());
  a->eval();
  b->eval();
  torch::Tensor va = a->encode(x), vb = b->encode(x);
  ASSERT_EQ(va.sizes(), (std::vector<int64_t>{3, m + 2 * n}));
  EXPECT_TRUE(torch::equal(va.narrow(1, 0, m), vb.narrow(1, 0, m)));
  EXPECT_TRUE(torch::allclose(vb.narrow(1, m, 2 * n), 0.25 * va.narrow(1, m, 2 * n), 1e-6, 1e-7));
  EXPECT_GT(va.narrow(1, m, 2 * n).abs().max().item<double>(), 1e-3);
  // The weight changes matching only: both decoders read the colour state itself.
  EXPECT_TRUE(torch::allclose(a->decode_reconstruction(va), b->decode_reconstruction(vb), 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(a->decode_prediction(va), b->decode_prediction(vb), 1e-5, 1e-6));
  // Darker frames: the motion state is the paper encoder's (it never sees the
  // cells, so it is blind to brightness); the colour state sees them.
  torch::Tensor vd = a->encode(0.5 * x);
  EXPECT_TRUE(torch::allclose(vd.narrow(1, 0, m), va.narrow(1, 0, m), 1e-4, 1e-5));
  EXPECT_GT((vd.narrow(1, m, 2 * n) - va.narrow(1, m, 2 * n)).abs().max().item<double>(), 1e-3);
  // The colour state reaches the decoded frames.
  torch::Tensor vz = va.clone();
  vz.narrow(1, m, 2 * n).zero_();
  EXPECT_GT((a->decode_reconstruction(vz) - a->decode_reconstruction(va)).abs().max().item<double>(), 1e-4);
  EXPECT_EQ(a->encoder->named_parameters().find("coarse.weight")->sizes(),
            (std::vector<int64_t>{n, o.channels() * 16}));
  EXPECT_EQ(a->decoder_pred->named_parameters().find("coarse.weight")->sizes(),
            (std::vector<int64_t>{o.channels() * 16, n}));
  EXPECT_THROW(a->decode_reconstruction(va.narrow(1, 0, m)), Error);  // a latent without its colour part
  // With the latent standardised before the decoders, the weight drops out too.
  const ModelOptions ob = ModelOptions(o).decoder_input_norm("batch");
  CompositeModel c(ob), d(ModelOptions(ob).colour_weight(4.0));
  for (auto& kv : c->named_parameters()) d->named_parameters()[kv.key()].copy_(kv.value());
  c->eval();
  d->eval();
  // Clips of clearly different brightness, so that every colour dimension
  // varies far more than the norm's ε (which the weight does change).
  torch::Tensor xs = x * torch::tensor({0.3f, 0.6f, 1.0f}).view({3, 1, 1, 1, 1});
  torch::Tensor vc = c->encode(xs), vdd = d->encode(xs);
  c->set_latent_statistics(vc.mean(0), vc.var(0));
  d->set_latent_statistics(vdd.mean(0), vdd.var(0));
  // Up to ε = 1e-5 of the norm against variances above 1e-4 (a few % of the
  // standardised values; the frames differ by about 2e-4).
  ASSERT_GT(vc.narrow(1, m, 2 * n).var(0).min().item<double>(), 1e-4);
  EXPECT_LT((c->decode_reconstruction(vc) - d->decode_reconstruction(vdd)).abs().max().item<double>(), 2e-3);
  EXPECT_THROW(CompositeModel(preset("tiny").colour_units(6)), Error);  // no coarse path to feed it
  EXPECT_THROW(CompositeModel(preset("tiny").coarse_grid(4).colour_units(-1)), Error);
  EXPECT_THROW(CompositeModel(ModelOptions(o).colour_weight(0.0)), Error);
  EXPECT_THROW(CompositeModel(ModelOptions(o).colour_weight(std::nan(""))), Error);
}

TEST(CompositeModel, CoarseImageIsAddedToTheDecoderOutputBeforeTheActivation) {
  ModelOptions o = preset("tiny").decoder_output("frames+diff").coarse_grid(2);
  CompositeModel m(o);
  m->eval();
  torch::NoGradGuard ng;
  torch::Tensor z = m->encode(random_frames(o, 2, 5, 41));
  auto params = m->decoder_recon->named_parameters();
  torch::Tensor w = *params.find("coarse.weight"), b = *params.find("coarse.bias");
  ASSERT_EQ(w.sizes(), (std::vector<int64_t>{2 * o.channels() * 4, o.fc_units()}));
  w.zero_();
  b.zero_();
  torch::Tensor y0 = m->decoder_recon->forward(z, o.frames_in());
  // Cells of the coarse image: [C_out, 2, 2]; the difference channels are
  // linear, so a cell pattern comes out as its bilinear resize to 16×16.
  torch::Tensor cells = torch::arange(2 * o.channels() * 4, torch::kFloat32).view({2 * o.channels(), 2, 2}) /
                        10;
  b.copy_(cells.flatten());
  torch::Tensor y1 = m->decoder_recon->forward(z, o.frames_in());
  torch::Tensor up = torch::nn::functional::interpolate(
      cells.unsqueeze(0), torch::nn::functional::InterpolateFuncOptions()
                              .size(std::vector<int64_t>{o.image_size(), o.image_size()})
                              .mode(torch::kBilinear)
                              .align_corners(false));
  const int64_t c = o.channels();
  for (int64_t t = 0; t < o.frames_in(); ++t) {
    torch::Tensor d = y1.select(1, t) - y0.select(1, t);  // [B, 2C, H, W]
    EXPECT_TRUE(torch::allclose(d.narrow(1, c, c), up.narrow(1, c, c).expand({2, c, 16, 16}), 1e-5, 1e-5));
    // The frames go through the sigmoid: brighter where the cells are larger.
    EXPECT_TRUE(torch::allclose(
        torch::logit(y1.select(1, t).narrow(1, 0, c)) - torch::logit(y0.select(1, t).narrow(1, 0, c)),
        up.narrow(1, 0, c).expand({2, c, 16, 16}), 1e-3, 1e-3));
  }
}

TEST(CompositeModel, LastFrameDecodersStartAsCopiesAndLearnAResidualFromVAndTheContent) {
  ModelOptions o = preset("tiny").decoder_context("last-frame").context_channels(4);
  CompositeModel m(o);
  const torch::Tensor x = random_frames(o, 2, 10, 43);
  const torch::Tensor in = x.narrow(1, 0, 5), last = in.select(1, 4);
  EXPECT_TRUE(torch::equal(m->context_frame(in), last));
  {
    m->eval();
    torch::NoGradGuard ng;
    const ModelOutput out = m->forward(in);
    // Zero residual at initialisation: every frame is the last observed one.
    EXPECT_TRUE(torch::allclose(out.recon, last.unsqueeze(1).expand_as(out.recon), 0, 1e-6));
    EXPECT_TRUE(torch::allclose(out.pred, last.unsqueeze(1).expand_as(out.pred), 0, 1e-6));
    EXPECT_TRUE(torch::equal(m->decode_prediction(out.latent, last), out.pred));
    // Without the frame, or with one for a decoder that reads V alone: errors.
    EXPECT_THROW(m->decode_prediction(out.latent), Error);
    EXPECT_THROW(m->decode_reconstruction(out.latent, last.narrow(1, 0, 1)), Error);
    CompositeModel plain(preset("tiny"));
    plain->eval();
    EXPECT_FALSE(plain->context_frame(in).defined());
    EXPECT_THROW(plain->decode_prediction(plain->encode(in), last), Error);
  }
  // The residual head's zero output layer still gets a gradient, and once it
  // is non-zero the frames depend on V and on the content path.
  m->train();
  const ModelOutput out = m->forward(in);
  (out.pred - x.narrow(1, 5, 5)).pow(2).mean().backward();
  auto params = m->decoder_pred->named_parameters();
  EXPECT_GT(params.find("head_out.weight")->grad().abs().sum().item<double>(), 0.0);
  {
    torch::NoGradGuard ng;
    params.find("head_out.weight")->normal_(0, 0.1);
    m->eval();
    const torch::Tensor z = m->encode(in);
    const torch::Tensor p0 = m->decode_prediction(z, last);
    EXPECT_GT((p0 - last.unsqueeze(1)).abs().max().item<double>(), 1e-4);
    EXPECT_GT((m->decode_prediction(z * 0.5, last) - p0).abs().max().item<double>(), 1e-6);  // reads V
    EXPECT_GT((m->decode_prediction(z, last.flip(3)) - p0).abs().max().item<double>(),
              1e-4);  // and the frame
  }
  // Options the content path cannot combine with are refused.
  EXPECT_THROW(validate_options(preset("tiny").decoder_context("last-frame").decoder_output("frames+diff")),
               Error);
  EXPECT_THROW(validate_options(preset("tiny").decoder_context("last-frame").coarse_grid(4)), Error);
  EXPECT_THROW(validate_options(preset("tiny").decoder_context("first-frame")), Error);
}

TEST(CompositeModel, LatentStatisticsReplaceTheRunningAverages) {
  ModelOptions o = preset("tiny").decoder_input_norm("batch");
  CompositeModel m(o);
  torch::NoGradGuard ng;
  m->eval();
  torch::Tensor x = random_frames(o, 6, 5, 51);
  torch::Tensor v = m->encode(x);
  m->set_latent_statistics(v.mean(0), v.var(0));
  EXPECT_TRUE(torch::allclose(m->latent_norm->running_mean, v.mean(0)));
  EXPECT_TRUE(torch::allclose(m->latent_norm->running_var, v.var(0)));
  // Eval mode now decodes V standardised with exactly these statistics.
  CompositeModel same(o);
  torch::NoGradGuard ng2;
  for (auto& kv : m->named_parameters()) same->named_parameters()[kv.key()].copy_(kv.value());
  same->latent_norm->running_mean.copy_(v.mean(0));
  same->latent_norm->running_var.copy_(v.var(0));
  same->eval();
  EXPECT_TRUE(torch::equal(m->decode_reconstruction(v), same->decode_reconstruction(v)));
  EXPECT_THROW(m->set_latent_statistics(v.mean(0).narrow(0, 0, 3), v.var(0)), std::exception);
  CompositeModel none(preset("tiny"));
  none->set_latent_statistics(v.mean(0), v.var(0));  // no-op without the norm
  EXPECT_FALSE(none->latent_norm);
}

TEST(CompositeModel, DifferenceLossAddsTheWeightedLossOfTheDifferences) {
  ModelOptions o = preset("tiny").decoder_output("frames+diff").diff_scale(5.0);
  CompositeModel m(o);
  m->eval();
  torch::NoGradGuard ng;
  torch::Tensor clips = random_frames(o, 2, o.frames_in() + o.frames_out(), 21);
  torch::Tensor tin = clips.narrow(1, 0, o.frames_in()), tfu = clips.narrow(1, o.frames_in(), o.frames_out());
  ModelOutput out = m->forward(tin);
  LossParts with = composite_loss(out, tin, tfu, LossOptions().diff_weight(3.0));
  ModelOutput frames_only = out;
  frames_only.recon_diff = torch::Tensor();
  frames_only.pred_diff = torch::Tensor();
  LossParts base = composite_loss(frames_only, tin, tfu, LossOptions());
  // The difference terms: the same loss of the emitted differences against
  // 5·(x_t − x_{t−1}) of the targets (the first future one from the last input).
  torch::Tensor din = temporal_differences(tin, {}, 5.0);
  torch::Tensor dfu = temporal_differences(tfu, tin.select(1, o.frames_in() - 1), 5.0);
  ModelOutput as_frames;
  as_frames.recon = out.recon_diff;
  as_frames.pred = out.pred_diff;
  LossParts diff = composite_loss(as_frames, din, dfu, LossOptions());
  // float32 sums: relative tolerance.
  auto near = [](double got, double want) { EXPECT_NEAR(got, want, 1e-5 * std::abs(want) + 1e-7); };
  near(with.recon_diff.item<double>(), diff.recon.item<double>());
  near(with.pred_diff.item<double>(), diff.pred.item<double>());
  near(with.recon.item<double>(), base.recon.item<double>() + 3.0 * diff.recon.item<double>());
  near(with.total.item<double>(), base.total.item<double>() + 3.0 * diff.total.item<double>());
  EXPECT_FALSE(base.recon_diff.defined());
}

TEST(CompositeModel, WrongInputShapeIsAnError) {
  ModelOptions o = preset("tiny");
  CompositeModel m(o);
  EXPECT_THROW(m->encode(torch::rand({1, 4, 3, 16, 16})), Error);
  EXPECT_THROW(m->encode(torch::rand({1, 5, 3, 32, 32})), Error);
  EXPECT_THROW(m->decode_prediction(torch::rand({1, 7})), Error);
}

TEST(CompositeModel, GradientsReachEveryParameter) {
  for (bool fused : {true, false}) {
    ModelOptions o = preset("tiny");
    CompositeModel m(o);
    m->set_kernels(fused ? KernelOptions() : KernelOptions::plain());
    m->train();
    torch::Tensor clip = random_frames(o, 2, 10, 2);
    ModelOutput out = m->forward(clip.narrow(1, 0, 5));
    LossParts l = composite_loss(out, clip.narrow(1, 0, 5), clip.narrow(1, 5, 5), {});
    l.total.backward();
    for (const auto& p : m->named_parameters()) {
      ASSERT_TRUE(p.value().grad().defined()) << p.key();
      EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << p.key() << " fused=" << fused;
    }
  }
}

TEST(CompositeModel, EvalIsDeterministicBitForBitAndTrainingIsNot) {
  ModelOptions o = preset("small-32");
  CompositeModel m(o);
  torch::Tensor x = random_frames(o, 2, 5, 3);
  m->eval();
  ModelOutput a, b;
  {
    torch::NoGradGuard ng;
    a = m->forward(x);
    b = m->forward(x);
  }
  EXPECT_TRUE(torch::equal(a.latent, b.latent));
  EXPECT_TRUE(torch::equal(a.recon, b.recon));
  EXPECT_TRUE(torch::equal(a.pred, b.pred));
  EXPECT_TRUE(torch::equal(m->encode(x), a.latent));  // with autograd on, same bits
  // Batch composition does not change a clip's latent.
  {
    torch::NoGradGuard ng;
    EXPECT_TRUE(torch::allclose(m->encode(x.narrow(0, 1, 1)), a.latent.narrow(0, 1, 1), 1e-5, 1e-6));
  }
  m->train();
  ModelOutput c = m->forward(x);
  EXPECT_FALSE(torch::equal(c.recon, a.recon));  // dropout and latent noise are on
}

// libtorch on one thread while in scope (the thread count before, after).
struct OneThread {
  int before = torch::get_num_threads();
  OneThread() { torch::set_num_threads(1); }
  ~OneThread() { torch::set_num_threads(before); }
};

// One forward pass of the first 5 frames of `clip` with `kernels`, the
// composite loss against all 10 and its backward pass; the parameters'
// gradients go to `grads`. A seeded call draws the same dropout and noise.
ModelOutput forward_and_grads(CompositeModel& m, const torch::Tensor& clip, const KernelOptions& kernels,
                              std::vector<torch::Tensor>& grads, int64_t seed = -1) {
  m->set_kernels(kernels);
  m->zero_grad();
  if (seed >= 0) torch::manual_seed(seed);
  ModelOutput out = m->forward(clip.narrow(1, 0, 5));
  composite_loss(out, clip.narrow(1, 0, 5), clip.narrow(1, 5, 5), {}).total.backward();
  for (const auto& p : m->parameters()) grads.push_back(p.grad().clone());
  return out;
}

// Two ways of computing the same maths, float32 sums in another order (and
// OpenBLAS/oneDNN pick kernels by thread count): outputs agree to the golden
// tests' 1e-4, gradients to 1e-3. tiny (6 fc units, layer norms over a few
// values each) amplifies rounding: in some suite runs on a busy machine its
// gradients differed by up to 3.4e-2 (alone the test passed every time), and
// on another CPU its decoded frames differed by 1.7e-4 while the latent
// agreed to 1e-4; so 1e-3 for its outputs and 5e-2 for its gradients. A
// kernel bug shows as differences of order 1.
void expect_same_maths(const ModelOutput (&outs)[2], const std::vector<torch::Tensor> (&grads)[2],
                       const std::string& name) {
  const bool tiny = name == "tiny";
  const double out_tol = tiny ? 1e-3 : 1e-4, grad_tol = tiny ? 5e-2 : 1e-3;
  EXPECT_LT(max_rel(outs[0].latent, outs[1].latent), out_tol) << name;
  EXPECT_LT(max_rel(outs[0].recon, outs[1].recon), out_tol) << name;
  EXPECT_LT(max_rel(outs[0].pred, outs[1].pred), out_tol) << name;
  ASSERT_EQ(grads[0].size(), grads[1].size()) << name;
  for (size_t i = 0; i < grads[0].size(); ++i)
    EXPECT_LT(max_rel(grads[0][i], grads[1][i]), grad_tol) << name << " parameter " << i;
}

TEST(CompositeModel, FusedKernelsMatchPlainOps) {
  // One thread: the float32 sums then run in one fixed order on every run.
  // With several threads the tiny network's gradients differed between runs
  // of this same test by up to 3 % when the machine was busy (its layer norms
  // over a few values amplify rounding), which says nothing about the kernels.
  OneThread one_thread;
  for (const char* name : {"tiny", "small-32"}) {
    ModelOptions o = preset(name);
    CompositeModel m(o);
    m->eval();
    torch::Tensor clip = random_frames(o, 2, 10, 4);
    std::vector<torch::Tensor> grads[2];
    ModelOutput outs[2];
    for (int v = 0; v < 2; ++v)
      outs[v] = forward_and_grads(m, clip, v == 0 ? KernelOptions() : KernelOptions::plain(), grads[v]);
    expect_same_maths(outs, grads, name);
  }
}

TEST(CompositeModel, TrainingModeJointGateConvolutionMatchesTheSplitOne) {
  // In training mode a spatial ConvLSTM convolves [x_t ; h] per step with the
  // whole gate weight (KernelOptions::joint_gate_conv); the other way convolves
  // the input half over all steps and the h half per step. Same maths: with
  // the same seed (same dropout masks and latent noise) outputs and gradients
  // agree. One thread, as above. In float64: the network has ReLUs, and in
  // float32 a draw of weights with a pre-activation within rounding of zero
  // flips that unit between the two orders of summation, which moved every
  // gradient of small-32 by about 1 % (one seed in twelve here; the forward
  // pass still agreed to 5e-7). In float64 the two orders differ by ~1e-15.
  OneThread one_thread;
  for (const char* name : {"tiny", "small-32"}) {
    ModelOptions o = preset(name);
    CompositeModel m(o);
    m->train();
    m->to(torch::kDouble);
    torch::Tensor clip = random_frames(o, 2, 10, 4).to(torch::kDouble);
    std::vector<torch::Tensor> grads[2];
    ModelOutput outs[2];
    for (int v = 0; v < 2; ++v)
      outs[v] = forward_and_grads(m, clip, KernelOptions().joint_gate_conv(v == 0), grads[v], /*seed=*/7);
    expect_same_maths(outs, grads, name);
  }
}

TEST(FusedOps, LstmGatesMatchReferenceValuesAndGradients) {
  torch::manual_seed(5);
  for (int variant = 0; variant < 4; ++variant) {
    const bool has_zh = variant & 1, has_c = variant & 2;
    torch::Tensor zx = torch::randn({3, 8, 5, 4}, torch::requires_grad());
    torch::Tensor zh = has_zh ? torch::randn({3, 8, 5, 4}, torch::requires_grad()) : torch::Tensor();
    torch::Tensor cp = has_c ? torch::randn({3, 2, 5, 4}, torch::requires_grad()) : torch::Tensor();
    torch::Tensor wc = torch::randn({3, 2, 5, 4}), wh = torch::randn({3, 2, 5, 4});
    std::vector<torch::Tensor> res[2];
    for (int v = 0; v < 2; ++v) {
      auto [c, h] = v == 0 ? lstm_gates(zx, zh, cp) : lstm_gates_reference(zx, zh, cp);
      std::vector<torch::Tensor> ins = {zx};
      if (has_zh) ins.push_back(zh);
      if (has_c) ins.push_back(cp);
      auto g = torch::autograd::grad({(c * wc).sum() + (h * wh).sum()}, ins);
      res[v] = {c.detach(), h.detach()};
      for (auto& t : g) res[v].push_back(t);
    }
    for (size_t i = 0; i < res[0].size(); ++i) {
      EXPECT_TRUE(torch::allclose(res[0][i], res[1][i], 1e-5, 1e-6))
          << "variant " << variant << " item " << i;
    }
  }
  // Only zh (the decoder's input-less top LSTM) and a vector cell.
  torch::Tensor zh = torch::randn({2, 12}, torch::requires_grad());
  auto [c1, h1] = lstm_gates({}, zh, {});
  auto [c2, h2] = lstm_gates_reference({}, zh, {});
  EXPECT_TRUE(torch::allclose(h1, h2, 1e-5, 1e-6));
  auto g1 = torch::autograd::grad({h1.sum()}, {zh});
  auto g2 = torch::autograd::grad({h2.sum()}, {zh});
  EXPECT_TRUE(torch::allclose(g1[0], g2[0], 1e-5, 1e-6));
}

TEST(FusedOps, ChannelsLastLstmGatesMatchNchwValuesAndGradientsAndKeepTheFormat) {
  torch::manual_seed(8);
  const auto cl = torch::MemoryFormat::ChannelsLast;
  for (int variant = 0; variant < 4; ++variant) {
    const bool has_zh = variant & 1, has_c = variant & 2;
    // 20 channels: the per-pixel runs are not a multiple of a vector.
    torch::Tensor zx = torch::randn({3, 80, 5, 4});
    torch::Tensor zh = has_zh ? torch::randn({3, 80, 5, 4}) : torch::Tensor();
    torch::Tensor cp = has_c ? torch::randn({3, 20, 5, 4}) : torch::Tensor();
    torch::Tensor wc = torch::randn({3, 20, 5, 4}), wh = torch::randn({3, 20, 5, 4});
    std::vector<torch::Tensor> res[2];
    for (int v = 0; v < 2; ++v) {
      auto leaf = [&](const torch::Tensor& t) {
        if (!t.defined()) return t;
        return (v == 0 ? t.contiguous(cl) : t.clone()).requires_grad_(true);
      };
      torch::Tensor x = leaf(zx), h0 = leaf(zh), c0 = leaf(cp);
      if (v == 0) ASSERT_FALSE(x.is_contiguous());  // really channels-last
      auto [c, h] = lstm_gates(x, h0, c0);
      EXPECT_EQ(is_channels_last(c), v == 0) << variant;
      EXPECT_EQ(is_channels_last(h), v == 0) << variant;
      {
        torch::NoGradGuard ng;  // the no-autograd pass gives the same values
        auto [c2, h2] = lstm_gates(x, h0, c0);
        EXPECT_TRUE(torch::equal(c2, c.detach()) && torch::equal(h2, h.detach())) << variant;
      }
      std::vector<torch::Tensor> ins = {x};
      if (has_zh) ins.push_back(h0);
      if (has_c) ins.push_back(c0);
      auto g = torch::autograd::grad({(c * wc).sum() + (h * wh).sum()}, ins);
      res[v] = {c.detach(), h.detach()};
      for (auto& t : g) res[v].push_back(t);
    }
    // Each value goes through the same vector code in either layout: the
    // same bits forward; gradients to float rounding.
    EXPECT_TRUE(torch::equal(res[0][0], res[1][0]) && torch::equal(res[0][1], res[1][1])) << variant;
    for (size_t i = 2; i < res[0].size(); ++i)
      EXPECT_TRUE(torch::allclose(res[0][i], res[1][i], 1e-5, 1e-6))
          << "variant " << variant << " item " << i;
  }
}

TEST(CompositeModel, ChannelsLastEncodingGivesTheNchwLatent) {
  // Encoding runs the stack in channels-last memory (KernelOptions): the
  // same function as in NCHW, float32 sums in another order.
  // small-32 with the paper's 32 channels in every stage (channels-last
  // needs kChannelsLastMinChannels), plain and with the motion encoder.
  for (const char* input : {"frames", "diff"}) {
    ModelOptions o = preset("small-32").stage_channels({32, 32, 32}).encoder_input(input);
    CompositeModel m(o);
    m->eval();
    torch::Tensor x = random_frames(o, 2, 5, 9);
    torch::NoGradGuard ng;
    m->set_kernels(KernelOptions().channels_last(false));
    EXPECT_FALSE(m->encoder->channels_last_encoding());
    torch::Tensor nchw = m->encode(x);
    m->set_kernels(KernelOptions());
    ASSERT_TRUE(m->encoder->channels_last_encoding());
    torch::Tensor cl = m->encode(x);
    EXPECT_LT(max_rel(cl, nchw), 1e-4) << input;
    EXPECT_GT(nchw.abs().max().item<double>(), 1e-3) << input;  // a latent, not zeros
    {
      torch::AutoGradMode with_grad(true);  // the same bits with autograd on
      EXPECT_TRUE(torch::equal(m->encode(x), cl)) << input;
    }
    // Its 5×5 gate convolutions run by Winograd: other sums, other
    // bits, the same function.
    m->set_kernels(KernelOptions().winograd(false));
    torch::Tensor direct = m->encode(x);
    EXPECT_FALSE(torch::equal(direct, cl)) << input;
    EXPECT_LT(max_rel(direct, nchw), 1e-4) << input;
    m->set_kernels(KernelOptions());
    // The cached Winograd weights follow the weights: changed in place (as
    // an optimiser step does), or replaced by a load.
    for (int change = 0; change < 2; ++change) {
      for (auto& p : m->encoder->parameters()) {
        if (change == 0) p.mul_(0.9).add_(0.01);
        else p.set_data(p.detach().clone() * 1.1);
      }
      torch::Tensor after = m->encode(x);
      m->set_kernels(KernelOptions().channels_last(false));
      torch::Tensor want = m->encode(x);
      m->set_kernels(KernelOptions());
      EXPECT_GT(max_rel(want, nchw), 1e-3) << input << " change " << change;  // another latent
      EXPECT_LT(max_rel(after, want), 1e-4) << input << " change " << change;
      nchw = want;
    }
    m->train();
    EXPECT_TRUE(m->encoder->channels_last_encoding());  // training takes the same path
  }
  // Narrow stacks stay NCHW, where it is faster.
  CompositeModel narrow(preset("small-32"));
  narrow->eval();
  EXPECT_FALSE(narrow->encoder->channels_last_encoding());
}

// Training through the channels-last encoder (Winograd gate convolutions
// forward, the direct convolution's gradient backward) against the NCHW
// encoder with direct convolutions: the same outputs to 1e-4 of their largest
// magnitude, and each parameter's gradient within 2e-2 of the other's norm
// (|a - b| / |b|). Winograd's outputs carry about 1e-5 relative rounding
// where the direct convolution's carry 1e-6, and a ReLU whose input is
// within that of zero is on in one path and off in the other: over ten
// draws of the weights the worst element differed by 4e-5 to 4.6e-2 of the
// largest, but every gradient kept the other's direction (cosine >= 0.99995,
// |a - b| / |b| 9.3e-3 at most); a kernel bug (a wrong layout, a missing
// term) moves it by order 1. The weights' seed is the draw with that worst
// case. One thread; no dropout, whose mask is drawn over the tensor's memory
// order and so differs between the two layouts (the latent noise is seeded
// and drawn in one layout).
TEST(CompositeModel, TrainingThroughTheChannelsLastEncoderGivesTheNchwGradients) {
  OneThread one_thread;
  for (const char* input : {"frames", "diff"}) {
    ModelOptions o = preset("small-32")
                         .stage_channels({32, 32, 32})
                         .encoder_input(input)
                         .encoder_dropout(0)
                         .decoder_dropout(0);
    torch::manual_seed(17);
    CompositeModel m(o);
    m->train();
    torch::Tensor clip = random_frames(o, 2, 10, 4);
    std::vector<torch::Tensor> grads[2];
    ModelOutput outs[2];
    for (int v = 0; v < 2; ++v) {
      const KernelOptions k = v == 0 ? KernelOptions() : KernelOptions().channels_last(false).winograd(false);
      outs[v] = forward_and_grads(m, clip, k, grads[v], /*seed=*/3);
      EXPECT_EQ(m->encoder->channels_last_encoding(), v == 0) << input;
    }
    EXPECT_LT(max_rel(outs[0].latent, outs[1].latent), 1e-4) << input;
    EXPECT_LT(max_rel(outs[0].recon, outs[1].recon), 1e-4) << input;
    EXPECT_LT(max_rel(outs[0].pred, outs[1].pred), 1e-4) << input;
    ASSERT_EQ(grads[0].size(), grads[1].size()) << input;
    for (size_t i = 0; i < grads[0].size(); ++i) {
      const torch::Tensor a = grads[0][i].to(torch::kDouble), b = grads[1][i].to(torch::kDouble);
      const double norm = b.norm().item<double>();
      if (norm == 0) continue;
      EXPECT_LT((a - b).norm().item<double>() / norm, 2e-2) << input << " parameter " << i;
    }
    EXPECT_FALSE(torch::equal(outs[0].latent, outs[1].latent)) << input;  // two paths, not one
  }
}

TEST(FusedOps, WinogradConvolutionMatchesTheDirectOneInValuesAndGradients) {
  // Sizes that are not multiples of the 4×4 tile or of the 16-channel block,
  // with and without bias; the reference is the direct convolution in float64.
  torch::manual_seed(8);
  const int64_t k = 5;
  for (bool with_bias : {true, false}) {
    const std::string what = with_bias ? "bias" : "no bias";
    torch::Tensor x = torch::randn({2, 20, 13, 10}).contiguous(torch::MemoryFormat::ChannelsLast);
    torch::Tensor w = torch::randn({36, 20, k, k}) * 0.1;
    torch::Tensor b = with_bias ? torch::randn({36}) : torch::Tensor();
    torch::Tensor want = torch::conv2d(x.to(torch::kDouble), w.to(torch::kDouble),
                                       with_bias ? b.to(torch::kDouble) : torch::Tensor(), 1, k / 2);
    torch::Tensor y;
    {
      torch::NoGradGuard ng;
      y = conv2d_winograd(x, w, b);
    }
    ASSERT_EQ(y.sizes(), want.sizes()) << what;
    EXPECT_TRUE(is_channels_last(y)) << what;
    EXPECT_LT(max_rel(y.to(torch::kDouble), want), 2e-5) << what;
    EXPECT_TRUE(torch::equal(conv2d_winograd(x.contiguous(), w, b, winograd_weight(w)), y)) << what;
    // With autograd: the same values, and the direct convolution's gradients.
    torch::Tensor xg = x.clone().requires_grad_(), wg = w.clone().requires_grad_();
    torch::Tensor bg = with_bias ? b.clone().requires_grad_() : torch::Tensor();
    torch::Tensor yg = conv2d_winograd(xg, wg, bg);
    EXPECT_TRUE(torch::equal(yg, y)) << what;
    torch::Tensor gy = torch::randn_like(yg);
    std::vector<torch::Tensor> ins = {xg, wg};
    if (with_bias) ins.push_back(bg);
    auto g1 = torch::autograd::grad({(yg * gy).sum()}, ins);
    auto g2 = torch::autograd::grad({(torch::conv2d(xg, wg, bg, 1, k / 2) * gy).sum()}, ins);
    for (size_t i = 0; i < ins.size(); ++i) EXPECT_LT(max_rel(g1[i], g2[i]), 1e-5) << what << " input " << i;
  }
  // The paper's first ConvLSTM: [x ; h] of 64 channels to 4·32 gates, 5×5.
  torch::Tensor x = torch::randn({1, 64, 24, 24}).contiguous(torch::MemoryFormat::ChannelsLast);
  torch::Tensor w = torch::randn({128, 64, 5, 5}) * 0.03, b = torch::randn({128});
  torch::NoGradGuard ng;
  EXPECT_LT(max_rel(conv2d_winograd(x, w, b).to(torch::kDouble),
                    torch::conv2d(x.to(torch::kDouble), w.to(torch::kDouble), b.to(torch::kDouble), 1, 2)),
            2e-5);
  EXPECT_THROW(conv2d_winograd(x, torch::randn({8, 64, 3, 3}), {}), Error);
  EXPECT_THROW(conv2d_winograd(x, torch::randn({8, 32, 5, 5}), {}), Error);
}

// The parallel dropout: the kept share is 1 - p (within 5 standard
// deviations of a binomial), kept values are x / (1 - p), the gradient is the
// mask, a seed repeats the mask and the next call draws another, a
// channels-last input keeps its layout, and neighbouring elements (two per
// hash) are not correlated.
TEST(FusedOps, DropoutKeepsOneMinusPScalesAndRepeatsWithTheSeed) {
  for (double p : {0.1, 0.5, 0.9}) {
    torch::Tensor x = (torch::rand({3, 7, 33, 17}) + 0.5).requires_grad_();
    torch::manual_seed(21);
    torch::Tensor y = episodic::dropout(x, p);
    const double n = static_cast<double>(x.numel());
    const torch::Tensor kept = y.ne(0);
    const double share = kept.to(torch::kDouble).mean().item<double>();
    EXPECT_NEAR(share, 1 - p, 5 * std::sqrt(p * (1 - p) / n)) << p;
    EXPECT_TRUE(torch::allclose(y.masked_select(kept), (x / (1 - p)).masked_select(kept), 1e-6, 1e-7)) << p;
    torch::Tensor g = torch::autograd::grad({y.sum()}, {x})[0];
    EXPECT_TRUE(torch::allclose(g, kept.to(torch::kFloat) / (1 - p), 1e-6, 1e-7)) << p;
    // Two elements come from each hash: their keep decisions independent.
    const torch::Tensor k = kept.flatten().to(torch::kDouble);
    const int64_t half = k.numel() / 2;
    const torch::Tensor even = k.slice(0, 0, 2 * half, 2), odd = k.slice(0, 1, 2 * half, 2);
    const double both = (even * odd).mean().item<double>();
    EXPECT_NEAR(both, (1 - p) * (1 - p), 5 * std::sqrt((1 - p) * (1 - p) / half)) << p;
    torch::manual_seed(21);
    EXPECT_TRUE(torch::equal(episodic::dropout(x, p), y)) << p;
    EXPECT_FALSE(torch::equal(episodic::dropout(x, p), y)) << p;
  }
  torch::Tensor c = torch::rand({2, 8, 5, 5}).contiguous(at::MemoryFormat::ChannelsLast);
  torch::Tensor yc = episodic::dropout(c, 0.3);
  EXPECT_TRUE(yc.is_contiguous(at::MemoryFormat::ChannelsLast));
  EXPECT_TRUE(torch::equal(episodic::dropout(c, 0.0), c));
  EXPECT_THROW(episodic::dropout(c, 1.0), Error);
}

TEST(FusedOps, StrideTwoTransposedConvEqualsAtenForOddKernels) {
  torch::manual_seed(6);
  for (int64_t k : {1, 3, 5, 7}) {
    torch::Tensor x = torch::randn({2, 3, 6, 5}, torch::requires_grad());
    torch::Tensor w = torch::randn({3, 4, k, k}, torch::requires_grad());
    torch::Tensor b = torch::randn({4}, torch::requires_grad());
    torch::Tensor y1 = conv_transpose2d_stride2(x, w, b);
    torch::Tensor y2 = torch::conv_transpose2d(x, w, b, 2, (k - 1) / 2, 1);
    ASSERT_EQ(y1.sizes(), y2.sizes()) << k;
    EXPECT_TRUE(torch::allclose(y1, y2, 1e-4, 1e-5)) << k;
    torch::Tensor gy = torch::randn_like(y1);
    auto g1 = torch::autograd::grad({(y1 * gy).sum()}, {x, w, b});
    auto g2 = torch::autograd::grad({(y2 * gy).sum()}, {x, w, b});
    for (int i = 0; i < 3; ++i) EXPECT_TRUE(torch::allclose(g1[i], g2[i], 1e-4, 1e-4)) << k << " " << i;
  }
}

TEST(CompositeLoss, HandComputedValue) {
  // x: one 1-channel 2×2 frame [[0,1],[0,0]], y = 0.
  //   MSE = 1/4; vertical |∂x| = [0,1] → mean 1/2; horizontal |∂x| = [1,0] → 1/2;
  //   GDL = ½(½ + ½) = ½; L = 0.6·¼ + 0.4·½ = 0.35 per frame.
  torch::Tensor x = torch::tensor({0.f, 1.f, 0.f, 0.f}).view({1, 1, 1, 2, 2});
  ModelOutput out;
  out.recon = torch::zeros({1, 1, 1, 2, 2});
  out.pred = torch::zeros({1, 2, 1, 2, 2});
  torch::Tensor xf = torch::cat({x, x}, 1);
  LossParts l = composite_loss(out, x, xf, {});
  EXPECT_NEAR(l.recon.item<double>(), 0.35, 1e-6);
  EXPECT_NEAR(l.pred.item<double>(), 0.70, 1e-6);  // summed over 2 frames
  EXPECT_NEAR(l.total.item<double>(), 1.05, 1e-6);
  LossParts m = composite_loss(out, x, xf, LossOptions().sum_frames(false));
  EXPECT_NEAR(m.pred.item<double>(), 0.35, 1e-6);
  LossParts e = composite_loss(out, x, xf, LossOptions().eta(0.0));
  EXPECT_NEAR(e.recon.item<double>(), 0.25, 1e-6);
  // A weight map of 2 everywhere doubles the loss; 1 everywhere changes nothing.
  LossParts w2 = composite_loss(out, x, xf, LossOptions().weight_recon(torch::full({1, 1, 1, 2, 2}, 2.0)));
  EXPECT_NEAR(w2.recon.item<double>(), 0.70, 1e-6);
  LossParts w1 = composite_loss(out, x, xf, LossOptions().weight_pred(torch::ones({1, 2, 1, 2, 2})));
  EXPECT_NEAR(w1.pred.item<double>(), 0.70, 1e-6);
  // Identical frames: zero loss.
  out.recon = x.clone();
  out.pred = xf.clone();
  EXPECT_NEAR(composite_loss(out, x, xf, {}).total.item<double>(), 0.0, 1e-12);
}

// The loss's image differences are one autograd node (composite_loss.cc,
// ForwardDifference): its gradient must be the narrow-and-subtract one's.
// The loss written here with narrows, in double, against composite_loss, at
// both GDL exponents, with a weight map, and for sizes 2 (no middle) and 7.
TEST(CompositeLoss, GradientEqualsTheNarrowFormulations) {
  torch::manual_seed(3);
  for (int64_t s : {2, 7})
    for (double alpha : {1.0, 2.0}) {
      const auto dbl = torch::TensorOptions().dtype(torch::kDouble);
      torch::Tensor x = torch::rand({2, 3, 2, s, s + 1}, dbl), xf = torch::rand({2, 2, 2, s, s + 1}, dbl);
      torch::Tensor w = torch::rand({2, 3, 1, s, s + 1}, dbl) + 0.5;
      torch::Tensor yr = torch::rand_like(x).requires_grad_(), yp = torch::rand_like(xf).requires_grad_();
      const LossOptions opt = LossOptions().gdl_alpha(alpha).weight_recon(w);
      ModelOutput out;
      out.recon = yr;
      out.pred = yp;
      const auto g = torch::autograd::grad({composite_loss(out, x, xf, opt).total}, {yr, yp});
      // The same loss by hand, the differences as two narrows.
      auto frame = [&](const torch::Tensor& y, const torch::Tensor& t, const torch::Tensor& wm) {
        const std::vector<int64_t> dims = {0, 2, 3, 4};
        auto wt = [&](torch::Tensor e, bool v, bool h) {
          if (!wm.defined()) return e;
          torch::Tensor c = wm;
          if (v) c = c.narrow(3, 1, c.size(3) - 1);
          if (h) c = c.narrow(4, 1, c.size(4) - 1);
          return e * c;
        };
        auto term = [&](const torch::Tensor& gt, const torch::Tensor& gy, bool v, bool h) {
          return wt((gt.abs() - gy.abs()).abs().pow(alpha), v, h).mean(dims);
        };
        auto diff = [](const torch::Tensor& a, int64_t d) {
          return a.narrow(d, 1, a.size(d) - 1) - a.narrow(d, 0, a.size(d) - 1);
        };
        torch::Tensor gdl = term(diff(t, 3), diff(y, 3), true, false) +
                            term(diff(t, 4), diff(y, 4), false, true);
        return ((1 - opt.eta()) * wt((t - y).pow(2), false, false).mean(dims) + opt.eta() * 0.5 * gdl).sum();
      };
      const auto r = torch::autograd::grad({frame(yr, x, w) + frame(yp, xf, {})}, {yr, yp});
      for (int i = 0; i < 2; ++i)
        EXPECT_TRUE(torch::allclose(g[i], r[i], 1e-12, 1e-14))
            << "size " << s << " alpha " << alpha << " " << i;
    }
}

TEST(CompositeModel, TinyPresetOverfitsOneClip) {
  ModelOptions o = preset("tiny");
  torch::manual_seed(7);
  CompositeModel m(o);
  m->train();
  // A structured clip: a bright square moving right over a dark background.
  torch::Tensor clip = torch::full({1, 10, 3, 16, 16}, 0.1);
  for (int t = 0; t < 10; ++t)
    clip.index_put_(
        {0, t, torch::indexing::Slice(), torch::indexing::Slice(5, 10), torch::indexing::Slice(t, t + 5)},
        0.9);
  torch::Tensor in = clip.narrow(1, 0, 5), fut = clip.narrow(1, 5, 5);
  torch::optim::Adam opt(m->parameters(), torch::optim::AdamOptions(1e-2));
  double first = 0, last = 0;
  for (int step = 0; step < 300; ++step) {
    opt.zero_grad();
    LossParts l = composite_loss(m->forward(in), in, fut, {});
    l.total.backward();
    opt.step();
    if (step == 0) first = l.total.item<double>();
  }
  m->eval();
  {
    torch::NoGradGuard ng;
    last = composite_loss(m->forward(in), in, fut, {}).total.item<double>();
  }
  EXPECT_LT(last, 0.1 * first) << "first " << first << " last " << last;
}

}  // namespace
}  // namespace episodic

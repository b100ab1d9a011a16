// The training loop end to end on the tiny preset and a few synthetic clips:
// resume equals uninterrupted, resume errors, validation metrics, the files
// of a run.
#include "train/trainer.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <optional>

#include "model/checkpoint.h"
#include "model/composite_model.h"
#include "train/metrics_log.h"
#include "train/recipe.h"
#include "train/run_dir.h"
#include "util/stop_signal.h"
#include "train/test_clips.h"
#include "util/error.h"
#include "util/file_util.h"
#include "testing/python.h"
#include "testing/temp_dir.h"

namespace episodic {
namespace {
namespace fs = std::filesystem;

fs::path fresh_dir(const std::string& name) {
  const fs::path d = testing::temp_root() / ("trainer_" + name);  // the trainer makes it
  fs::remove_all(d);
  return d;
}

class TrainerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const ModelOptions m = preset("tiny");
    frames_ = static_cast<int>(m.frames_in() + m.frames_out());
    size_ = static_cast<int>(m.image_size());
    opt_.preset = "tiny";
    opt_.batch = 2;
    opt_.seed = 5;
    opt_.schedule.log_every = 1;
    opt_.schedule.val_every = 2;
    opt_.schedule.checkpoint_every = 100;
    opt_.data.val_fraction = 0.2;
    opt_.data.loader_threads = 2;
    data_ = std::make_unique<TrainingData>(testing::moving_square_data(10, frames_, size_, 3, opt_.data));
  }

  TrainSummary run(const fs::path& out, int64_t steps, bool resume, int64_t stop_at = -1) {
    TrainOptions o = opt_;
    o.out = out;
    o.schedule.steps = steps;
    o.resume = resume;
    StopSignal stop;
    TrainHooks hooks;
    hooks.quiet = true;
    hooks.stop = &stop;
    if (stop_at > 0)
      hooks.after_step = [&](int64_t s) {
        if (s == stop_at) stop.request();
      };
    return train(o, *data_, hooks);
  }

  static std::vector<torch::Tensor> parameters_of(const fs::path& ckpt) {
    Checkpoint c = load_checkpoint(ckpt);
    std::vector<torch::Tensor> out;
    for (const auto& p : c.model->parameters()) out.push_back(p.detach().clone());
    return out;
  }

  int frames_ = 10, size_ = 16;
  TrainOptions opt_;
  std::unique_ptr<TrainingData> data_;
};

TEST_F(TrainerTest, ResumeAfterStopEqualsUninterrupted) {
  const fs::path a = fresh_dir("straight"), b = fresh_dir("resumed");
  TrainSummary sa = run(a, 6, false);
  EXPECT_EQ(sa.final_step, 6);
  EXPECT_FALSE(sa.interrupted);

  // Stopped as if by Ctrl-C after step 3: a checkpoint at 3, then resume to 6.
  TrainSummary sb = run(b, 6, false, /*stop_at=*/3);
  EXPECT_TRUE(sb.interrupted);
  EXPECT_EQ(sb.final_step, 3);
  ASSERT_TRUE(fs::exists(RunDir(b).checkpoint_path(3)));
  TrainSummary sc = run(b, 6, true);
  EXPECT_EQ(sc.start_step, 3);
  EXPECT_EQ(sc.final_step, 6);

  auto pa = parameters_of(RunDir(a).checkpoint_path(6));
  auto pb = parameters_of(RunDir(b).checkpoint_path(6));
  ASSERT_EQ(pa.size(), pb.size());
  int64_t changed = 0;
  auto p0 = parameters_of(RunDir(b).checkpoint_path(3));
  for (size_t i = 0; i < pa.size(); ++i) {
    EXPECT_TRUE(torch::equal(pa[i], pb[i])) << "parameter " << i << " differs";
    changed += !torch::equal(pa[i], p0[i]);
  }
  EXPECT_GT(changed, 0) << "steps 4..6 changed no parameter";
  // The metrics of the resumed run continue the first part's steps.
  auto recs = read_metrics(RunDir(b).metrics_path());
  int64_t last_train_step = 0;
  for (const auto& r : recs)
    if (r["kind"] == "train") {
      EXPECT_GT(r["step"].get<int64_t>(), last_train_step);
      last_train_step = r["step"].get<int64_t>();
    }
  EXPECT_EQ(last_train_step, 6);
}

TEST_F(TrainerTest, MinutesCapCuttingTheStepsShortIsRecorded) {
  const fs::path d = fresh_dir("capped");
  // A cap far below what 100,000 steps take: training stops on time, and says so.
  opt_.schedule.minutes = 0.5 / 60;
  TrainSummary s = run(d, 100000, false);
  EXPECT_TRUE(s.time_capped);
  EXPECT_FALSE(s.interrupted);
  EXPECT_EQ(s.target_steps, 100000);
  EXPECT_LT(s.final_step, 100000);
  int stops = 0;
  for (const auto& r : read_metrics(RunDir(d).metrics_path()))
    if (r["kind"] == "stop") {
      ++stops;
      EXPECT_EQ(r["reason"], "minutes");
      EXPECT_EQ(r["step"].get<int64_t>(), s.final_step);
      EXPECT_EQ(r["target_steps"].get<int64_t>(), 100000);
    }
  EXPECT_EQ(stops, 1);
  // Reaching the steps first is no cut.
  const fs::path e = fresh_dir("not_capped");
  opt_.schedule.minutes = 10;
  TrainSummary t = run(e, 2, false);
  EXPECT_FALSE(t.time_capped);
  EXPECT_EQ(t.final_step, 2);
  fs::remove_all(d);
  fs::remove_all(e);
}

TEST_F(TrainerTest, GradientClippingIsRecordedAndTrains) {
  const fs::path d = fresh_dir("clip");
  opt_.optim.clip_grad_norm = 0.05;
  TrainSummary s = run(d, 3, false);
  EXPECT_EQ(s.final_step, 3);
  ASSERT_TRUE(s.last_val.has_value());
  EXPECT_TRUE(std::isfinite(s.last_val->loss));
  TrainOptions recorded;
  apply_config_file(RunDir(d).options_path(), recorded);
  EXPECT_DOUBLE_EQ(recorded.optim.clip_grad_norm, 0.05);
  fs::remove_all(d);
}

TEST_F(TrainerTest, InitFromStartsFromTheModelAndAFrozenEncoderKeepsItsWeights) {
  const fs::path base = fresh_dir("init_base"), tuned = fresh_dir("init_frozen"),
                 free = fresh_dir("init_free");
  run(base, 3, false);
  const fs::path start = RunDir(base).model_path();
  Checkpoint b = load_checkpoint(start);

  opt_.init_from = start;
  opt_.freeze_encoder = true;
  opt_.seed = 9;  // other data order and dropout: only the weights come from `start`
  run(tuned, 3, false);
  Checkpoint t = load_checkpoint(RunDir(tuned).model_path());
  auto encoder_b = b.model->encoder->named_parameters(true);
  for (const auto& p : t.model->encoder->named_parameters(true))
    EXPECT_TRUE(torch::equal(p.value(), encoder_b[p.key()]))
        << "frozen encoder parameter " << p.key() << " moved";
  int64_t decoder_changed = 0, decoder_total = 0;
  auto recon_b = b.model->decoder_recon->named_parameters(true);
  for (const auto& p : t.model->decoder_recon->named_parameters(true)) {
    ++decoder_total;
    decoder_changed += !torch::equal(p.value(), recon_b[p.key()]);
  }
  EXPECT_GT(decoder_changed, decoder_total / 2) << "the decoder did not train";
  // The run records both, so that a resume keeps them.
  TrainOptions recorded;
  apply_config_file(RunDir(tuned).options_path(), recorded);
  EXPECT_EQ(recorded.init_from, start);
  EXPECT_TRUE(recorded.freeze_encoder);

  // Without the freeze the encoder trains too, from the same start.
  opt_.freeze_encoder = false;
  run(free, 3, false);
  Checkpoint f = load_checkpoint(RunDir(free).model_path());
  int64_t encoder_changed = 0;
  for (const auto& p : f.model->encoder->named_parameters(true))
    encoder_changed += !torch::equal(p.value(), encoder_b[p.key()]);
  EXPECT_GT(encoder_changed, 0);
  for (const auto& d : {base, tuned, free}) fs::remove_all(d);
}

TEST_F(TrainerTest, InitFromAnotherNetworkOrAFreezeWithoutItIsRefused) {
  const fs::path base = fresh_dir("init_other"), d = fresh_dir("init_refused");
  opt_.preset = "cpu-64";
  opt_.data.val_fraction = 0.2;
  const ModelOptions m = preset("cpu-64");
  TrainingData other = testing::moving_square_data(10, static_cast<int>(m.frames_in() + m.frames_out()),
                                                   static_cast<int>(m.image_size()), 3, opt_.data);
  {
    TrainOptions o = opt_;
    o.out = base;
    o.schedule.steps = 1;
    TrainHooks h;
    h.quiet = true;
    train(o, other, h);
  }
  opt_.preset = "tiny";
  opt_.init_from = RunDir(base).model_path();
  try {
    run(d, 1, false);
    ADD_FAILURE() << "a cpu-64 model was accepted as the start of a tiny one";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(RunDir(base).model_path().string()), std::string::npos) << e.what();
  }
  TrainOptions o = opt_;
  o.out = d;
  o.schedule.steps = 1;
  o.init_from.clear();
  o.freeze_encoder = true;
  try {
    validate(o);
    ADD_FAILURE() << "--freeze-encoder without --init-from was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--init-from"), std::string::npos) << e.what();
  }
  fs::remove_all(base);
  fs::remove_all(d);
}

TEST_F(TrainerTest, SavedModelStandardisesWithItsOwnEncodersStatistics) {
  // decoder_input_norm "batch": eval mode must standardise V with the mean
  // and variance of the final encoder's latents, not with running averages
  // of earlier batches (which came from earlier encoders, with dropout).
  const fs::path d = fresh_dir("latent_stats");
  opt_.recipe = "motion-label";
  run(d, 4, false);
  Checkpoint c = load_checkpoint(RunDir(d).model_path());
  ASSERT_TRUE(c.model->latent_norm);
  const ClipSource& src = data_->source();
  const auto& train = data_->train_indices();
  std::vector<uint8_t> rgb(src.clip_bytes() * train.size());
  for (size_t k = 0; k < train.size(); ++k) src.read_into(train[k], rgb.data() + src.clip_bytes() * k);
  torch::Tensor x = torch::from_blob(
                        rgb.data(),
                        {static_cast<int64_t>(train.size()), src.frames(), src.height(), src.width(), 3},
                        torch::kUInt8)
                        .permute({0, 1, 4, 2, 3})
                        .to(torch::kFloat32)
                        .div(255.0);
  c.model->eval();
  torch::NoGradGuard ng;
  torch::Tensor v = c.model->encode(x.narrow(1, 0, c.options.frames_in()));
  EXPECT_TRUE(torch::allclose(c.model->latent_norm->running_mean, v.mean(0), 1e-4, 1e-5));
  EXPECT_TRUE(torch::allclose(c.model->latent_norm->running_var, v.var(0), 1e-3, 1e-6));
  fs::remove_all(d);
}

TEST_F(TrainerTest, EveryRecipeTrainsAndRecordsWhatTheModelNeeds) {
  for (const std::string& name : recipe_names()) {
    const fs::path d = fresh_dir("recipe_" + name);
    opt_.recipe = name;
    opt_.schedule.checkpoint_every = 1;
    opt_.schedule.keep_checkpoints = 5;
    TrainSummary s = run(d, 3, false);
    EXPECT_EQ(s.final_step, 3) << name;
    ASSERT_TRUE(s.last_val.has_value()) << name;
    EXPECT_TRUE(std::isfinite(s.last_val->loss)) << name;
    // The model options the recipe needs travel with the weights, so memorize
    // and recall build the same network without knowing the recipe.
    Checkpoint c = load_checkpoint(RunDir(d).model_path());
    // Both recipes beside "paper" read the standardised frames' differences
    // and draw from the last frame; none has the colour path.
    const bool fast = name != "paper";
    EXPECT_EQ(c.options.decoder_context(), fast ? "last-frame" : "none") << name;
    EXPECT_EQ(c.options.input_norm(), fast ? "frame" : "none") << name;
    EXPECT_EQ(c.options.encoder_input(), fast ? "diff" : "frames") << name;
    EXPECT_EQ(c.options.coarse_grid(), 0) << name;
    EXPECT_EQ(c.options.fc_units(), preset("tiny").fc_units()) << name;
    EXPECT_EQ(c.options.colour_units(), 0) << name;
    EXPECT_EQ(c.options.latent_dim(), 2 * preset("tiny").fc_units()) << name;
    EXPECT_FALSE(c.model->encoder->named_parameters().contains("coarse.weight")) << name;
    EXPECT_FALSE(c.model->encoder->named_parameters().contains("colour_lstm.weight")) << name;
    EXPECT_EQ(c.options.decoder_output(), "frames") << name;
    EXPECT_EQ(c.options.diff_scale(), 1.0) << name;
    // The stack reads the differences alone (3 channels) or the frames alone (3).
    EXPECT_EQ(c.model->encoder->named_parameters().find("down0.weight")->size(1), 3) << name;
    // Encoder and decoders learn from the first step.
    Checkpoint first = load_checkpoint(RunDir(d).checkpoint_path(1));
    auto same = [](torch::nn::Module& a, torch::nn::Module& b) {
      auto pa = a.parameters(), pb = b.parameters();
      for (size_t i = 0; i < pa.size(); ++i)
        if (!torch::equal(pa[i], pb[i])) return false;
      return true;
    };
    EXPECT_FALSE(same(*first.model->encoder, *c.model->encoder)) << name;
    EXPECT_FALSE(same(*first.model->decoder_recon, *c.model->decoder_recon)) << name;
    fs::remove_all(d);
  }
  try {
    make_recipe("flow", OptimOptions{});
    FAIL() << "unknown recipe accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("motion-neighbours"), std::string::npos) << e.what();
  }
}

TEST_F(TrainerTest, ALabelRecipeOnUnlabelledClipsIsAnErrorNamingTheData) {
  EXPECT_TRUE(make_recipe("motion-label", OptimOptions{})->needs_labels());
  EXPECT_FALSE(make_recipe("motion-neighbours", OptimOptions{})->needs_labels());
  const TrainingData unlabelled = testing::moving_square_data(12, frames_, size_, 5, opt_.data,
                                                              /*labelled=*/false);
  const fs::path d = fresh_dir("unlabelled");
  opt_.recipe = "motion-label";
  opt_.out = d;
  opt_.schedule.steps = 2;
  TrainHooks hooks;
  hooks.quiet = true;
  try {
    train(opt_, unlabelled, hooks);
    FAIL() << "trained a label recipe on unlabelled clips";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("trains on class labels"), std::string::npos) << m;
    EXPECT_NE(m.find("moving squares (12 clips)"), std::string::npos) << m;
  }
  EXPECT_FALSE(fs::exists(RunDir(d).model_path()));
  // The recipe itself refuses clips without labels.
  ModelOptions mo = preset("tiny");
  const auto recipe = make_recipe("motion-label", OptimOptions{});
  recipe->adapt(mo);
  CompositeModel m(mo);
  EXPECT_THROW(recipe->run(m, torch::rand({2, mo.frames_in() + mo.frames_out(), 3, size_, size_})), Error);
  fs::remove_all(d);
  // The label-free recipe that uses a supervised term trains on the same clips.
  for (const char* name : {"motion-neighbours"}) {
    const fs::path dn = fresh_dir(std::string("unlabelled_") + name);
    opt_.recipe = name;
    opt_.out = dn;
    const TrainSummary s = train(opt_, unlabelled, hooks);
    EXPECT_EQ(s.final_step, 2) << name;
    EXPECT_TRUE(fs::exists(RunDir(dn).model_path())) << name;
    fs::remove_all(dn);
  }
}

// The gradients of every parameter after `run` (which runs a step's forward
// and backward on m), from zero.
std::vector<torch::Tensor> gradients_after(CompositeModel& m, const std::function<void()>& run) {
  for (auto& p : m->parameters()) p.mutable_grad() = torch::Tensor();
  run();
  std::vector<torch::Tensor> g;
  for (const auto& p : m->parameters()) g.push_back(p.grad().defined() ? p.grad().clone() : torch::Tensor());
  return g;
}

TEST(BatchParts, APartedBatchHasTheWholeBatchsGradientAndRepeats) {
  const auto recipe = make_recipe("paper", OptimOptions());
  // Without dropout and latent noise a step is deterministic, so the parts'
  // gradients must add up to the whole batch's, to float rounding (each
  // within 1e-4 of the tensor's largest whole-batch gradient).
  // tiny, and small-32 (the preset whose batches the trainer parts).
  for (const char* name : {"tiny", "small-32"}) {
    torch::manual_seed(1);
    CompositeModel w(preset(name).encoder_dropout(0).decoder_dropout(0).latent_noise(0));
    w->train();
    const int64_t size = w->options().image_size();
    const torch::Tensor x = torch::rand({5, 10, 3, size, size});
    double whole_loss = 0;
    const auto whole = gradients_after(w, [&] {
      RecipeOutput r = recipe->run(w, x);
      whole_loss = r.loss.total.item<double>();
      r.loss.total.backward();
    });
    for (int64_t parts : {2, 3, 5}) {  // 2 + 3, 1 + 2 + 2, one clip each
      double loss = 0;
      const auto g = gradients_after(
          w, [&] { loss = recipe->run_in_parts(w, x, torch::Tensor(), parts).loss.total.item<double>(); });
      EXPECT_NEAR(loss, whole_loss, 1e-6 * whole_loss) << name << " " << parts;
      ASSERT_EQ(g.size(), whole.size());
      for (size_t i = 0; i < g.size(); ++i) {
        ASSERT_TRUE(g[i].defined()) << name << " " << parts << " " << i;
        const double scale = whole[i].abs().max().item<double>() + 1e-12;
        EXPECT_LT((g[i] - whole[i]).abs().max().item<double>(), 1e-4 * scale)
            << name << " " << parts << " parameter " << i;
      }
    }
  }
  // With dropout and noise (the preset's), a seeded parted step repeats
  // exactly, whatever order its threads ran in.
  torch::manual_seed(2);
  CompositeModel d(preset("tiny"));
  d->train();
  const torch::Tensor clips = torch::rand({5, 10, 3, 16, 16});
  auto seeded = [&] {
    return gradients_after(d, [&] {
      torch::manual_seed(9);
      recipe->run_in_parts(d, clips, torch::Tensor(), 2);
    });
  };
  const auto a = seeded();
  for (int rep = 0; rep < 3; ++rep) {
    const auto b = seeded();
    for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(torch::equal(a[i], b[i])) << rep << " parameter " << i;
  }
  // A part's error reaches the caller; so does a count of parts the batch
  // cannot have.
  EXPECT_THROW(recipe->run_in_parts(d, torch::rand({4, 3, 3, 16, 16}), torch::Tensor(), 2), Error);
  EXPECT_THROW(recipe->run_in_parts(d, clips, torch::Tensor(), 6), Error);
  EXPECT_THROW(recipe->run_in_parts(d, clips, torch::Tensor(), 0), Error);
}

TEST(BatchParts, TheStagedMotionStepHasTheWholeBatchsGradient) {
  // motion-neighbours: its contrastive terms and V's standardisation compare
  // the clips of the batch. Without dropout and noise the only draws are
  // the views, which both ways draw first from the same seed.
  for (const char* name : {"motion-neighbours", "motion-label"}) {
    const auto recipe = make_recipe(name, OptimOptions());
    ModelOptions o = preset("tiny").encoder_dropout(0).decoder_dropout(0).latent_noise(0);
    recipe->adapt(o);
    torch::manual_seed(3);
    CompositeModel m(o);
    m->train();
    const torch::Tensor clips = torch::rand({6, 10, 3, 16, 16});
    const torch::Tensor labels = torch::tensor({0, 1, 0, 1, 2, -1}, torch::kLong);
    double whole_loss = 0;
    const auto whole = gradients_after(m, [&] {
      torch::manual_seed(11);
      RecipeOutput r = recipe->run(m, clips, labels);
      whole_loss = r.loss.total.item<double>();
      r.loss.total.backward();
    });
    for (int64_t parts : {2, 4}) {  // 3 + 3, 1 + 2 + 1 + 2
      double loss = 0;
      const auto g = gradients_after(m, [&] {
        torch::manual_seed(11);
        loss = recipe->run_in_parts(m, clips, labels, parts).loss.total.item<double>();
      });
      EXPECT_NEAR(loss, whole_loss, 1e-5 * whole_loss) << name << " " << parts;
      ASSERT_EQ(g.size(), whole.size());
      for (size_t i = 0; i < g.size(); ++i) {
        ASSERT_EQ(g[i].defined(), whole[i].defined()) << name << " " << parts << " " << i;
        if (!whole[i].defined()) continue;
        const double scale = whole[i].abs().max().item<double>() + 1e-12;
        EXPECT_LT((g[i] - whole[i]).abs().max().item<double>(), 1e-4 * scale)
            << name << " " << parts << " parameter " << i;
      }
    }
    // A frozen encoder: only the decoders get gradients.
    for (auto& p : m->encoder->parameters()) p.set_requires_grad(false);
    const auto frozen = gradients_after(m, [&] { recipe->run_in_parts(m, clips, labels, 2); });
    size_t k = 0;
    for (const auto& p : m->named_parameters())
      EXPECT_EQ(frozen[k++].defined(), p.value().requires_grad()) << name << " " << p.key();
  }
}

TEST(BatchParts, OnlySmallStepsAreParted) {
  const auto paper = make_recipe("paper", OptimOptions());
  const auto neighbours = make_recipe("motion-neighbours", OptimOptions());
  CompositeModel tiny(preset("tiny"));
  EXPECT_EQ(batch_parts(*paper, tiny, 4, 2), 2);
  EXPECT_EQ(batch_parts(*paper, tiny, 1, 2), 1);  // one clip: one part
  EXPECT_EQ(batch_parts(*paper, tiny, 4, 1), 1);  // one thread
  EXPECT_EQ(batch_parts(*paper, tiny, 3, 8), 3);  // no more parts than clips
  // The motion recipes run in parts (staged); "paper" on a model that
  // standardises V over the batch does not.
  ModelOptions o = preset("tiny");
  neighbours->adapt(o);
  CompositeModel motion(o);
  EXPECT_EQ(batch_parts(*neighbours, motion, 4, 2), 2);
  EXPECT_EQ(batch_parts(*paper, motion, 4, 2), 1);
  // cpu-64: 7.2 train GFLOP a clip. 2 clips a part is small enough, 8 is not.
  CompositeModel cpu64(preset("cpu-64"));
  EXPECT_EQ(batch_parts(*paper, cpu64, 2, 2), 2);
  EXPECT_EQ(batch_parts(*paper, cpu64, 16, 2), 1);
}

TEST(Contrastive, SupervisedContrastIsTheMeanLogSoftmaxOfTheSameClassRows) {
  // Rows 0 and 1 share class 0, row 2 is class 1 alone, row 3 unlabelled.
  const torch::Tensor z = torch::tensor({{1.0, 0.0}, {0.8, 0.6}, {0.0, 1.0}, {-1.0, 0.0}});
  const torch::Tensor y = torch::tensor({0, 0, 1, -1}, torch::kLong);
  const double t = 0.5;
  // Only rows 0 and 1 have a positive (each other); by hand, with cosines
  // (the rows are unit vectors): row 0 sees 0.8, 0, -1; row 1 sees 0.8, 0.6, -0.8.
  const double l0 = -(0.8 / t - std::log(std::exp(0.8 / t) + std::exp(0.0) + std::exp(-1.0 / t)));
  const double l1 = -(0.8 / t - std::log(std::exp(0.8 / t) + std::exp(0.6 / t) + std::exp(-0.8 / t)));
  EXPECT_NEAR(supervised_contrast(z, y, t).item<double>(), (l0 + l1) / 2, 1e-5);
  // The scale of a row does not matter (cosine), and the loss falls as the
  // class comes together.
  EXPECT_NEAR(supervised_contrast(z * 3, y, t).item<double>(), (l0 + l1) / 2, 1e-5);
  const torch::Tensor closer = torch::tensor({{1.0, 0.0}, {0.99, 0.14}, {0.0, 1.0}, {-1.0, 0.0}});
  EXPECT_LT(supervised_contrast(closer, y, t).item<double>(), supervised_contrast(z, y, t).item<double>());
  // No positives anywhere: a zero that still carries a gradient.
  const torch::Tensor lone = torch::randn({3, 4}).requires_grad_(true);
  const torch::Tensor zero = supervised_contrast(lone, torch::tensor({0, 1, -1}, torch::kLong), t);
  EXPECT_EQ(zero.item<double>(), 0.0);
  zero.backward();
  EXPECT_TRUE(lone.grad().defined());
  EXPECT_THROW(supervised_contrast(z, torch::tensor({0, 1}, torch::kLong), t), Error);
}

TEST(Contrastive, InfoNceRanksTheOwnPositiveAboveHardNegatives) {
  torch::manual_seed(3);
  const torch::Tensor a = torch::randn({6, 8});
  // Positives equal to the anchors: a low loss; the hard negatives equal to
  // the anchors instead: a high one (chance among 6 + 1 candidates or worse).
  const double good = info_nce(a, a, {-a}, 0.1).item<double>();
  const double bad = info_nce(a, torch::randn({6, 8}), {a}, 0.1).item<double>();
  EXPECT_LT(good, 0.05);
  EXPECT_GT(bad, std::log(7.0));
  EXPECT_THROW(info_nce(a, torch::randn({5, 8}), {}, 0.1), Error);
}

TEST(Contrastive, ViewKeepsShapeRangeAndTimeOrder) {
  torch::manual_seed(4);
  // A bright square moving right over 5 frames of 16x16: in the view, its
  // column of greatest brightness still moves right.
  torch::Tensor x = torch::full({2, 5, 3, 16, 16}, 0.2);
  for (int t = 0; t < 5; ++t)
    x.index_put_({torch::indexing::Slice(), t, torch::indexing::Slice(), torch::indexing::Slice(5, 10),
                  torch::indexing::Slice(2 + 2 * t, 6 + 2 * t)},
                 0.9);
  const torch::Tensor v = contrastive_view(x);
  EXPECT_EQ(v.sizes(), x.sizes());
  EXPECT_GE(v.min().item<double>(), 0.0);
  EXPECT_LE(v.max().item<double>(), 1.0);
  EXPECT_FALSE(torch::allclose(v, x));
  for (int64_t b = 0; b < 2; ++b) {
    const torch::Tensor col = v[b].mean({1, 2}).argmax(1);  // [T] brightest column per frame
    EXPECT_LT(col[0].item<int64_t>(), col[4].item<int64_t>()) << b;
  }
}

TEST(Standardise, FramesTakeTheClipsAverageExposure) {
  torch::manual_seed(5);
  torch::Tensor base = torch::rand({1, 1, 3, 8, 8}).expand({1, 4, 3, 8, 8}).clone();
  torch::Tensor gain = torch::tensor({0.6, 0.9, 1.1, 1.4}).view({1, 4, 1, 1, 1});
  const torch::Tensor drifted = base * gain + 0.05 * gain;
  const torch::Tensor s = standardise_frames(drifted);
  for (int t = 1; t < 4; ++t) EXPECT_TRUE(torch::allclose(s[0][t], s[0][0], 1e-4, 1e-4)) << t;
  EXPECT_NEAR(s.mean().item<double>(), drifted.mean().item<double>(), 1e-4);
}

TEST_F(TrainerTest, RunFolderHoldsCheckpointsMetricsModelAndChart) {
  const fs::path d = fresh_dir("files");
  opt_.schedule.checkpoint_every = 1;
  opt_.schedule.keep_checkpoints = 2;
  TrainSummary s = run(d, 4, false);
  RunDir run_dir(d);
  auto ckpts = run_dir.checkpoints();
  ASSERT_EQ(ckpts.size(), 2u);
  EXPECT_EQ(ckpts[0].step, 3);
  EXPECT_EQ(ckpts[1].step, 4);
  EXPECT_TRUE(fs::exists(run_dir.model_path()));
  EXPECT_TRUE(fs::exists(run_dir.chart_path()));
  EXPECT_TRUE(fs::exists(run_dir.options_path()));
  Checkpoint c = load_checkpoint(ckpts[1].path);
  EXPECT_EQ(c.step, 4);
  auto st = nlohmann::json::parse(c.train_state_json);
  EXPECT_EQ(st["train_state_version"], kTrainStateVersion);
  EXPECT_EQ(st["recipe"], "paper");
  EXPECT_EQ(st["seed"], 5);
  EXPECT_EQ(st["options"]["preset"], "tiny");
  Checkpoint m = load_checkpoint(run_dir.model_path());
  EXPECT_TRUE(m.train_state_json.empty());
  ASSERT_TRUE(s.last_val);
  EXPECT_TRUE(std::isfinite(s.last_train_loss));
  int train_records = 0, val_records = 0;
  for (const auto& r : read_metrics(run_dir.metrics_path()))
    (r["kind"] == "train" ? train_records : val_records)++;
  EXPECT_EQ(train_records, 4);
  EXPECT_EQ(val_records, 2);  // steps 2 and 4
  // A second fresh run into the same folder is refused (nothing overwritten).
  EXPECT_THROW(run(d, 4, false), Error);
}

TEST_F(TrainerTest, PythonReadsTheTrainingStateAndWeights) {
  const auto py = episodic::testing::find_python({"torch"});
  ASSERT_TRUE(py)
      << "no Python with torch (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-torch";
  const fs::path d = fresh_dir("python");
  run(d, 2, false);
  const fs::path ckpt = RunDir(d).checkpoint_path(2), out = d / "py.txt";
  // What docs/training.md tells a user to do.
  const std::string script =
      "import json, sys, torch\n"
      "ck = torch.jit.load(sys.argv[1], map_location='cpu')\n"
      "st = json.loads(ck.train_state_json)\n"
      "n = sum(p.numel() for p in ck.model.parameters())\n"
      "open(sys.argv[2], 'w').write('%d %s %s %d' % (st['step'], st['recipe'], "
      "json.loads(ck.options_json)['name'], n))\n";
  write_file_atomic(d / "read.py", script);
  const std::string cmd = *py + " " + (d / "read.py").string() + " " + ckpt.string() + " " + out.string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  int64_t n = 0;
  for (const auto& p : load_checkpoint(ckpt).model->parameters()) n += p.numel();
  EXPECT_EQ(read_file(out), "2 paper tiny " + std::to_string(n));
}

TEST_F(TrainerTest, ValidationBaselineMatchesADirectComputation) {
  const fs::path d = fresh_dir("val");
  TrainSummary s = run(d, 1, false);
  ASSERT_TRUE(s.last_val);
  const ValMetrics& v = *s.last_val;
  const auto& val = data_->val_indices();
  ASSERT_EQ(v.clips, static_cast<int64_t>(val.size()));
  ASSERT_EQ(v.psnr_baseline.size(), static_cast<size_t>(frames_));
  ASSERT_EQ(v.psnr_recon.size(), 5u);
  // Mean-colour baseline computed here with plain loops over the uint8 clips.
  const ClipSource& src = data_->source();
  std::vector<uint8_t> clip(src.clip_bytes());
  const size_t px = static_cast<size_t>(size_) * size_;
  for (int t = 0; t < frames_; ++t) {
    double psnr_sum = 0;
    for (size_t i : val) {
      src.read_into(i, clip.data());
      double mean[3] = {0, 0, 0};
      for (int f = 0; f < 5; ++f)
        for (size_t p = 0; p < px; ++p)
          for (int c = 0; c < 3; ++c) mean[c] += clip[(f * px + p) * 3 + c] / 255.0;
      for (double& m : mean) m /= 5.0 * px;
      double se = 0;
      for (size_t p = 0; p < px; ++p)
        for (int c = 0; c < 3; ++c) {
          const double e = clip[(t * px + p) * 3 + c] / 255.0 - mean[c];
          se += e * e;
        }
      psnr_sum += 10 * std::log10(1.0 / (se / (3.0 * px)));
    }
    EXPECT_NEAR(v.psnr_baseline[t], psnr_sum / val.size(), 1e-3) << "frame " << t;
  }
  for (double p : v.psnr_recon) EXPECT_TRUE(std::isfinite(p) && p > 0);
  EXPECT_GT(v.loss, 0);
  EXPECT_NEAR(v.loss, v.loss_recon + v.loss_pred, 1e-6 * std::max(1.0, v.loss));
}

TEST_F(TrainerTest, ResumeRefusesWhatCannotContinue) {
  const fs::path d = fresh_dir("refuse");
  run(d, 2, false);
  const fs::path ckpt = RunDir(d).checkpoint_path(2);
  ASSERT_TRUE(fs::exists(ckpt));

  auto expect_error = [&](const std::string& needle, auto&& body) {
    try {
      body();
      ADD_FAILURE() << "no error (expected one mentioning '" << needle << "')";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  // Another preset.
  expect_error("preset", [&] {
    TrainOptions o = opt_;
    o.out = d;
    o.resume = true;
    o.schedule.steps = 4;
    o.preset = "cpu-64";
    StopSignal stop;
    TrainHooks h;
    h.quiet = true;
    h.stop = &stop;
    const ModelOptions m = preset("cpu-64");
    TrainingData other = testing::moving_square_data(10, static_cast<int>(m.frames_in() + m.frames_out()),
                                                     static_cast<int>(m.image_size()), 3, o.data);
    train(o, other, h);
  });
  // Other hyper-parameters of the same preset.
  expect_error("hyper-parameter", [&] {
    opt_.no_dropout = true;
    run(d, 4, true);
  });
  opt_.no_dropout = false;
  // Another seed.
  expect_error("seed", [&] {
    opt_.seed = 6;
    run(d, 4, true);
  });
  opt_.seed = 5;
  // A wrong training-state version.
  {
    Checkpoint c = load_checkpoint(ckpt);
    auto st = nlohmann::json::parse(c.train_state_json);
    st["train_state_version"] = kTrainStateVersion + 1;
    torch::optim::Adam adam(c.model->parameters());
    adam.load(*c.optimizer);
    save_checkpoint(ckpt, c.model, &adam, c.step, st.dump());
  }
  expect_error("version", [&] { run(d, 4, true); });
  // A truncated file.
  {
    std::string bytes = read_file(ckpt);
    write_file_atomic(ckpt, bytes.substr(0, bytes.size() / 2));
  }
  expect_error(ckpt.filename().string(), [&] { run(d, 4, true); });
  // No checkpoint at all.
  expect_error("no checkpoint", [&] { run(fresh_dir("empty"), 4, true); });
}

}  // namespace
}  // namespace episodic

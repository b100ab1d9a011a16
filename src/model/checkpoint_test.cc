// Checkpoint round trip and the errors for truncated, foreign, wrong-version
// and wrong-options files.
#include "model/checkpoint.h"
#include "model/composite_loss.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "util/error.h"
#include "util/file_util.h"
#include "testing/temp_dir.h"

namespace episodic {
namespace {

namespace fs = std::filesystem;

using episodic::testing::temp_dir;

// Expects load_checkpoint(path) to throw an Error that names the file and
// contains `needle`.
void expect_load_error(const fs::path& path, const std::string& needle) {
  try {
    load_checkpoint(path);
    FAIL() << "expected an error for " << path;
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path.string()), std::string::npos) << msg;
    EXPECT_NE(msg.find(needle), std::string::npos) << msg;
  }
}

TEST(Checkpoint, OptionsJsonRoundTripAndErrors) {
  for (const auto& name : preset_names()) {
    ModelOptions o = preset(name);
    ModelOptions back = options_from_json(options_to_json(o), "test");
    EXPECT_EQ(options_to_json(back), options_to_json(o));
  }
  // encoder_input is written only when not the default, so models trained
  // before it existed keep their options text and fingerprint.
  EXPECT_EQ(options_to_json(preset("tiny")).find("encoder_input"), std::string::npos);
  const ModelOptions diff = preset("tiny").encoder_input("frames+diff");
  EXPECT_EQ(options_from_json(options_to_json(diff), "test").encoder_input(), "frames+diff");
  EXPECT_EQ(options_from_json(options_to_json(preset("tiny").encoder_input("diff")), "test").encoder_input(),
            "diff");
  EXPECT_EQ(options_to_json(preset("tiny")).find("input_norm"), std::string::npos);
  const ModelOptions normed = preset("tiny").input_norm("frame");
  EXPECT_EQ(options_from_json(options_to_json(normed), "test").input_norm(), "frame");
  std::string flow = options_to_json(normed);
  flow.replace(flow.find("\"frame\""), 7, "\"flow\"");
  EXPECT_THROW(options_from_json(flow, "x"), Error);
  const ModelOptions bn = preset("tiny").decoder_input_norm("batch");
  EXPECT_EQ(options_from_json(options_to_json(bn), "test").decoder_input_norm(), "batch");
  EXPECT_EQ(options_to_json(preset("tiny")).find("decoder_output"), std::string::npos);
  EXPECT_EQ(options_to_json(preset("tiny")).find("diff_scale"), std::string::npos);
  const ModelOptions dout = preset("tiny").decoder_output("frames+diff").diff_scale(5.0);
  const ModelOptions dback = options_from_json(options_to_json(dout), "test");
  EXPECT_EQ(dback.decoder_output(), "frames+diff");
  EXPECT_EQ(dback.diff_scale(), 5.0);
  EXPECT_EQ(options_to_json(preset("tiny")).find("coarse_grid"), std::string::npos);
  EXPECT_EQ(options_from_json(options_to_json(preset("tiny").coarse_grid(4)), "test").coarse_grid(), 4);
  EXPECT_EQ(options_to_json(preset("tiny").coarse_grid(4)).find("colour_"), std::string::npos);
  const ModelOptions colour = options_from_json(
      options_to_json(preset("tiny").coarse_grid(4).colour_units(8).colour_weight(0.3)), "test");
  EXPECT_EQ(colour.colour_units(), 8);
  EXPECT_EQ(colour.colour_weight(), 0.3);
  EXPECT_EQ(colour.latent_dim(), 2 * preset("tiny").fc_units() + 16);
  std::string j = options_to_json(preset("tiny"));
  EXPECT_THROW(options_from_json(j.substr(0, j.size() - 1) + ",\"encoder_input\":\"flow\"}", "x"), Error);
  std::string extra = j.substr(0, j.size() - 1) + ",\"colour\":1}";
  EXPECT_THROW(options_from_json(extra, "x"), Error);
  EXPECT_THROW(options_from_json("{\"name\":\"tiny\"}", "x"), Error);
  EXPECT_THROW(options_from_json("not json", "x"), Error);
}

TEST(Checkpoint, RecipeOptionsAndRunningStatisticsRoundTrip) {
  fs::path dir = temp_dir("roundtrip_bn");
  ModelOptions o = preset("tiny")
                       .decoder_input_norm("batch")
                       .encoder_input("frames+diff")
                       .decoder_output("frames+diff")
                       .diff_scale(5.0)
                       .coarse_grid(4)
                       .colour_units(8)
                       .colour_weight(0.3);
  CompositeModel m(o);
  torch::Tensor x = torch::rand({3, 10, 3, 16, 16});
  m->train();
  {
    torch::NoGradGuard ng;
    m->forward(x.narrow(1, 0, 5));  // moves the running statistics off their start
  }
  m->eval();
  save_checkpoint(dir / "m.pt", m, nullptr, 1, "");
  Checkpoint c = load_checkpoint(dir / "m.pt");
  EXPECT_EQ(options_to_json(c.options), options_to_json(o));
  EXPECT_TRUE(torch::equal(c.model->latent_norm->running_mean, m->latent_norm->running_mean));
  EXPECT_TRUE(torch::equal(c.model->latent_norm->running_var, m->latent_norm->running_var));
  EXPECT_EQ(model_fingerprint(c.model), model_fingerprint(m));
  c.model->eval();
  torch::NoGradGuard ng;
  EXPECT_TRUE(torch::equal(m->forward(x.narrow(1, 0, 5)).recon, c.model->forward(x.narrow(1, 0, 5)).recon));
  fs::remove_all(dir);
}

TEST(Checkpoint, LastFrameDecodersRoundTrip) {
  fs::path dir = temp_dir("roundtrip_context");
  ModelOptions o = preset("tiny")
                       .encoder_input("diff")
                       .input_norm("frame")
                       .decoder_context("last-frame")
                       .context_channels(6);
  CompositeModel m(o);
  {
    torch::NoGradGuard ng;
    for (auto& p : m->decoder_pred->parameters()) p.normal_(0, 0.05);  // a non-zero residual head
  }
  m->eval();
  save_checkpoint(dir / "m.pt", m, nullptr, 1, "");
  Checkpoint c = load_checkpoint(dir / "m.pt");
  EXPECT_EQ(c.options.decoder_context(), "last-frame");
  EXPECT_EQ(c.options.context_channels(), 6);
  EXPECT_EQ(model_fingerprint(c.model), model_fingerprint(m));
  c.model->eval();
  torch::NoGradGuard ng;
  const torch::Tensor x = torch::rand({2, 5, 3, 16, 16});
  EXPECT_TRUE(torch::equal(m->forward(x).pred, c.model->forward(x).pred));
  // A model without the field reads as "none" (older checkpoints).
  EXPECT_EQ(options_from_json(options_to_json(preset("tiny")), "t").decoder_context(), "none");
  EXPECT_EQ(options_to_json(preset("tiny")).find("decoder_context"), std::string::npos);
  fs::remove_all(dir);
}

TEST(Checkpoint, SaveLoadGivesIdenticalOutputsAndFingerprint) {
  fs::path dir = temp_dir("roundtrip");
  ModelOptions o = preset("tiny");
  CompositeModel m(o);
  torch::optim::Adam opt(m->parameters(), torch::optim::AdamOptions(1e-3));
  torch::Tensor x = torch::rand({2, 10, 3, 16, 16});
  // One step so the optimizer has state worth saving.
  m->train();
  composite_loss(m->forward(x.narrow(1, 0, 5)), x.narrow(1, 0, 5), x.narrow(1, 5, 5), {}).total.backward();
  opt.step();
  m->eval();
  const fs::path path = dir / "ckpt.pt";
  save_checkpoint(path, m, &opt, 17, "{\"seed\":3}");
  ASSERT_TRUE(fs::exists(path));
  for (const auto& e : fs::directory_iterator(dir)) EXPECT_EQ(e.path(), path) << "stray temporary";

  Checkpoint c = load_checkpoint(path);
  EXPECT_EQ(options_to_json(c.options), options_to_json(o));
  EXPECT_EQ(c.step, 17);
  EXPECT_EQ(c.train_state_json, "{\"seed\":3}");
  EXPECT_EQ(model_fingerprint(c.model), model_fingerprint(m));
  ASSERT_TRUE(c.optimizer.has_value());
  torch::optim::Adam opt2(c.model->parameters(), torch::optim::AdamOptions(1e-3));
  opt2.load(*c.optimizer);
  c.model->eval();
  torch::NoGradGuard ng;
  ModelOutput a = m->forward(x.narrow(1, 0, 5)), b = c.model->forward(x.narrow(1, 0, 5));
  EXPECT_TRUE(torch::equal(a.latent, b.latent));
  EXPECT_TRUE(torch::equal(a.recon, b.recon));
  EXPECT_TRUE(torch::equal(a.pred, b.pred));

  // A model-only file has no optimizer; another model has another fingerprint.
  save_checkpoint(dir / "weights.pt", m);
  EXPECT_FALSE(load_checkpoint(dir / "weights.pt").optimizer.has_value());
  CompositeModel other(o);
  EXPECT_NE(model_fingerprint(other), model_fingerprint(m));
  fs::remove_all(dir);
}

TEST(Checkpoint, TruncatedMissingAndForeignFilesAreErrorsNamingTheFile) {
  fs::path dir = temp_dir("corrupt");
  CompositeModel m(preset("tiny"));
  const fs::path good = dir / "good.pt";
  save_checkpoint(good, m);
  const std::string bytes = read_file(good);
  for (double frac : {0.0, 0.1, 0.5, 0.9, 0.99}) {
    const fs::path cut = dir / ("cut" + std::to_string(static_cast<int>(frac * 100)) + ".pt");
    write_file_atomic(cut, bytes.substr(0, static_cast<size_t>(bytes.size() * frac)));
    expect_load_error(cut, "checkpoint");
  }
  expect_load_error(dir / "absent.pt", "no such file");
  // A libtorch archive that is not a checkpoint.
  torch::serialize::OutputArchive foreign;
  foreign.write("weights", torch::ones({3}));
  foreign.save_to((dir / "foreign.pt").string());
  expect_load_error(dir / "foreign.pt", "format");
  fs::remove_all(dir);
}

// Writes a checkpoint with one entry replaced, to test the reader's checks.
void write_variant(const fs::path& path, CompositeModel& m, int64_t version, const std::string& options) {
  torch::serialize::OutputArchive a;
  a.write("format", c10::IValue(std::string("episodic-checkpoint")));
  a.write("version", c10::IValue(version));
  a.write("options_json", c10::IValue(options));
  a.write("step", c10::IValue(int64_t{0}));
  a.write("train_state_json", c10::IValue(std::string()));
  a.write("has_optimizer", c10::IValue(false));
  torch::serialize::OutputArchive w;
  m->save(w);
  a.write("model", w);
  a.save_to(path.string());
}

TEST(Checkpoint, WrongVersionAndWrongOptionsAreErrorsNamingTheFile) {
  fs::path dir = temp_dir("variants");
  CompositeModel m(preset("tiny"));
  const std::string tiny = options_to_json(preset("tiny"));
  write_variant(dir / "v.pt", m, kCheckpointVersion + 1, tiny);
  expect_load_error(dir / "v.pt", "version");
  // Options that build a different network than the weights hold.
  write_variant(dir / "o.pt", m, kCheckpointVersion, options_to_json(preset("tiny").fc_units(7)));
  expect_load_error(dir / "o.pt", "shape");
  write_variant(dir / "s.pt", m, kCheckpointVersion,
                options_to_json(preset("tiny").stage_channels({3, 4, 4}).stage_kernels({3, 3, 3})));
  expect_load_error(dir / "s.pt", "missing");
  write_variant(dir / "u.pt", m, kCheckpointVersion, tiny.substr(0, tiny.size() - 1) + ",\"x\":1}");
  expect_load_error(dir / "u.pt", "unknown model option");
  // The plain module layout (nn::Module::save) is what save_checkpoint writes.
  write_variant(dir / "ok.pt", m, kCheckpointVersion, tiny);
  EXPECT_EQ(model_fingerprint(load_checkpoint(dir / "ok.pt").model), model_fingerprint(m));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace episodic

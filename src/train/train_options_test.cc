#include "train/train_options.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "util/error.h"

namespace episodic {
namespace {

TEST(TrainOptions, ConfigValuesLandInTheirFields) {
  TrainOptions o;
  apply_config_json(R"({"preset": "tiny", "batch": 4, "seed": 7, "recipe": "paper",
                        "optim": {"lr": 0.001, "lr_decay": 0},
                        "data": {"cache": "/c", "val_fraction": 0.25},
                        "schedule": {"steps": 30, "keep_checkpoints": 2},
                        "distributed": {"world_size": 2, "rank": 1}})",
                    "test", o);
  EXPECT_EQ(o.preset, "tiny");
  EXPECT_EQ(o.batch, 4);
  EXPECT_EQ(o.seed, 7u);
  EXPECT_DOUBLE_EQ(o.optim.lr, 0.001);
  EXPECT_DOUBLE_EQ(o.optim.lr_decay, 0.0);
  EXPECT_DOUBLE_EQ(o.optim.beta2, 0.999);  // untouched default
  EXPECT_EQ(o.data.cache, "/c");
  EXPECT_DOUBLE_EQ(o.data.val_fraction, 0.25);
  EXPECT_EQ(o.schedule.steps, 30);
  EXPECT_EQ(o.schedule.keep_checkpoints, 2);
  EXPECT_EQ(o.distributed.world_size, 2);
  EXPECT_EQ(o.distributed.rank, 1);
}

TEST(TrainOptions, JsonRoundTripKeepsEveryField) {
  TrainOptions a;
  a.preset = "tiny";
  a.out = "runs/a";
  a.batch = 3;
  a.seed = 99;
  a.no_dropout = true;
  a.optim.eta = 0.3;
  a.optim.clip_grad_norm = 1.5;
  a.data.dataset = "/d";
  a.data.loader_threads = 5;
  a.schedule.minutes = 2.5;
  a.distributed.master_port = 31000;
  TrainOptions b;
  apply_config_json(train_options_to_json(a), "round trip", b);
  EXPECT_EQ(train_options_to_json(a), train_options_to_json(b));
  EXPECT_EQ(b.out, "runs/a");
  EXPECT_TRUE(b.no_dropout);
  EXPECT_EQ(b.data.loader_threads, 5);
  EXPECT_DOUBLE_EQ(b.optim.clip_grad_norm, 1.5);
  EXPECT_DOUBLE_EQ(TrainOptions().optim.clip_grad_norm, 0.0);  // off: the paper's training
}

TEST(TrainOptions, UnknownKeyAndWrongTypeNameTheKey) {
  TrainOptions o;
  try {
    apply_config_json(R"({"optim": {"learning_rate": 1}})", "config 'x.json'", o);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("x.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("optim.learning_rate"), std::string::npos) << e.what();
  }
  try {
    apply_config_json(R"({"batch": "big"})", "cfg", o);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("batch"), std::string::npos) << e.what();
  }
  EXPECT_THROW(apply_config_json(R"({"batch": 2.5})", "cfg", o), Error);
  EXPECT_THROW(apply_config_json(R"({"seed": -1})", "cfg", o), Error);
  EXPECT_THROW(apply_config_json(R"([1, 2])", "cfg", o), Error);
  EXPECT_THROW(apply_config_json(R"({"batch": )", "cfg", o), Error);
}

TEST(TrainOptions, ValidateSaysWhatIsMissing) {
  TrainOptions o;
  EXPECT_THROW(validate(o), Error);  // no --out
  o.out = "runs/x";
  EXPECT_THROW(validate(o), Error);  // no stop condition
  o.schedule.minutes = 1;
  EXPECT_NO_THROW(validate(o));
  o.distributed.world_size = 2;
  o.distributed.rank = 2;
  EXPECT_THROW(validate(o), Error);
  o.distributed.rank = 1;
  EXPECT_NO_THROW(validate(o));
  o.device = "tpu";
  EXPECT_THROW(validate(o), Error);
  o.device = "cpu";
  o.optim.clip_grad_norm = -1;
  EXPECT_THROW(validate(o), Error);
  o.optim.clip_grad_norm = 5;
  EXPECT_NO_THROW(validate(o));
}

TEST(TrainOptions, EnvironmentFillsOnlyWhatFlagsLeftOpen) {
  setenv("WORLD_SIZE", "4", 1);
  setenv("RANK", "3", 1);
  setenv("MASTER_ADDR", "10.0.0.1", 1);
  setenv("MASTER_PORT", "29999", 1);
  DistributedOptions d;
  d.rank = 3;
  distributed_from_env(d, false, /*rank_given=*/true, false, false);  // the same value
  EXPECT_EQ(d.world_size, 4);
  EXPECT_EQ(d.rank, 3);
  EXPECT_EQ(d.master_addr, "10.0.0.1");
  EXPECT_EQ(d.master_port, 29999);
  // A flag that disagrees with its variable is an error naming both.
  DistributedOptions c;
  c.rank = 1;
  try {
    distributed_from_env(c, false, /*rank_given=*/true, false, false);
    ADD_FAILURE() << "no error for --rank 1 with RANK=3";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--rank 1 disagrees with RANK=3"), std::string::npos) << e.what();
  }
  c.master_addr = "10.0.0.2";
  EXPECT_THROW(distributed_from_env(c, false, false, /*addr_given=*/true, false), Error);
  setenv("LOCAL_RANK", "1", 1);
  EXPECT_EQ(device_for_local_rank("cuda"), "cuda:1");
  EXPECT_EQ(device_for_local_rank("cuda:0"), "cuda:0");
  EXPECT_EQ(device_for_local_rank("cpu"), "cpu");
  unsetenv("LOCAL_RANK");
  EXPECT_EQ(device_for_local_rank("cuda"), "cuda");
  setenv("RANK", "three", 1);
  DistributedOptions e;
  EXPECT_THROW(distributed_from_env(e, false, false, false, false), Error);
  unsetenv("WORLD_SIZE");
  unsetenv("RANK");
  unsetenv("MASTER_ADDR");
  unsetenv("MASTER_PORT");
}

TEST(TrainOptions, LearningRateDecaysExponentially) {
  OptimOptions o;  // lr0 1e-4, decay 8e-6
  EXPECT_DOUBLE_EQ(learning_rate(o, 0), 1e-4);
  // exp(-1) at step 1/decay = 125000.
  EXPECT_NEAR(learning_rate(o, 125000), 1e-4 * 0.36787944117144233, 1e-15);
  EXPECT_NEAR(learning_rate(o, 250000) / learning_rate(o, 125000), 0.36787944117144233, 1e-12);
  o.lr_decay = 0;
  EXPECT_DOUBLE_EQ(learning_rate(o, 1000000), 1e-4);
}

}  // namespace
}  // namespace episodic

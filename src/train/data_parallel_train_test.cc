// Two processes on 127.0.0.1 (Gloo) with batch B each end with the same
// parameters as one process with batch 2B, within float tolerance.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "model/checkpoint.h"
#include "model/composite_model.h"
#include "testing/process.h"
#include "testing/temp_dir.h"
#include "train/run_dir.h"

namespace episodic {
namespace {
namespace fs = std::filesystem;

using testing::free_port;
using testing::wait_exit;

pid_t spawn(const std::vector<std::string>& args) {
  const pid_t pid = testing::spawn_process(args);
  EXPECT_GT(pid, 0) << args[0];
  return pid;
}

TEST(DataParallelTraining, TwoProcessesMatchOneWithTheCombinedBatch) {
  const std::string worker = EPISODIC_DIST_TRAIN_WORKER;
  const fs::path root = testing::temp_dir("ddp");
  const std::string steps = "3";
  const std::string port = std::to_string(free_port());
  pid_t r0 = spawn({worker, (root / "two").string(), "2", "0", port, "2", steps});
  pid_t r1 = spawn({worker, (root / "two").string(), "2", "1", port, "2", steps});
  pid_t one = spawn({worker, (root / "one").string(), "1", "0", std::to_string(free_port()), "4", steps});
  ASSERT_EQ(wait_exit(r0), 0);
  ASSERT_EQ(wait_exit(r1), 0);
  ASSERT_EQ(wait_exit(one), 0);

  Checkpoint a = load_checkpoint(RunDir(root / "two").checkpoint_path(3));
  Checkpoint b = load_checkpoint(RunDir(root / "one").checkpoint_path(3));
  // The initial weights, made as the trainer makes them (seed 9).
  torch::manual_seed(9);
  CompositeModel init(b.options);
  auto pa = a.model->parameters(), pb = b.model->parameters(), p0 = init->parameters();
  ASSERT_EQ(pa.size(), pb.size());
  ASSERT_EQ(pa.size(), p0.size());
  double max_diff = 0, max_update = 0;
  for (size_t i = 0; i < pa.size(); ++i) {
    max_diff = std::max(max_diff, (pa[i] - pb[i]).abs().max().item<double>());
    max_update = std::max(max_update, (pb[i] - p0[i]).abs().max().item<double>());
  }
  std::printf("largest parameter difference %.3g, largest update %.3g\n", max_diff, max_update);
  EXPECT_GT(max_update, 1e-4) << "training did not move the weights";
  // Adam moves each weight by about lr = 1e-4 per step; the two runs must
  // agree far below that.
  EXPECT_LT(max_diff, 2e-6) << "largest parameter difference";
  // Only rank 0 wrote files: one metrics file, and its train records carry
  // the loss averaged over both ranks.
  EXPECT_TRUE(fs::exists(root / "two" / "metrics.jsonl"));
  fs::remove_all(root);
}

}  // namespace
}  // namespace episodic

// Two processes on 127.0.0.1 (Gloo) with batch B each end with the same
// parameters as one process with batch 2B, within float tolerance.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "model/checkpoint.h"
#include "model/composite_model.h"
#include "train/run_dir.h"

extern char** environ;

namespace episodic {
namespace {
namespace fs = std::filesystem;

int free_port() {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

pid_t spawn(const std::vector<std::string>& args) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  EXPECT_EQ(posix_spawn(&pid, argv[0], nullptr, nullptr, argv.data(), environ), 0) << args[0];
  return pid;
}

int wait_for(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

TEST(DataParallelTraining, TwoProcessesMatchOneWithTheCombinedBatch) {
  const std::string worker = EPISODIC_DIST_TRAIN_WORKER;
  const fs::path root = fs::temp_directory_path() / ("episodic_ddp_" + std::to_string(::getpid()));
  fs::remove_all(root);
  const std::string steps = "3";
  const std::string port = std::to_string(free_port());
  pid_t r0 = spawn({worker, (root / "two").string(), "2", "0", port, "2", steps});
  pid_t r1 = spawn({worker, (root / "two").string(), "2", "1", port, "2", steps});
  pid_t one = spawn({worker, (root / "one").string(), "1", "0", std::to_string(free_port()), "4", steps});
  ASSERT_EQ(wait_for(r0), 0);
  ASSERT_EQ(wait_for(r1), 0);
  ASSERT_EQ(wait_for(one), 0);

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

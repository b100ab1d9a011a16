// Data-parallel `episodic train` started as users start it: one command per
// rank, from a dataset folder with no cache built yet, configured by flags or
// by the variables torchrun sets; a rank killed mid-run; a resumed run.
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include "model/checkpoint.h"
#include "testing/episodic_cli.h"
#include "testing/process.h"
#include "testing/temp_dir.h"
#include "train/metrics_log.h"
#include "train/run_dir.h"
#include "util/file_util.h"

namespace episodic {
namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

using testing::free_port;

struct Proc {
  pid_t pid = -1;
  fs::path log;  ///< stdout and stderr
  int status = -1;
  std::string output() const { return testing::read_log(log); }
};

// Starts `episodic ARGS...` with `env` added to this process's environment,
// output to `log`.
Proc start(const std::vector<std::string>& args, const std::vector<std::string>& env, const fs::path& log) {
  testing::SpawnOptions o;
  o.log = log;
  o.env = env;
  Proc p;
  p.log = log;
  p.pid = testing::spawn_episodic(args, o);
  EXPECT_GT(p.pid, 0) << "cannot start " << testing::episodic_binary();
  return p;
}

int wait_for(Proc& p) { return p.status = testing::wait_exit(p.pid); }

// Waits at most `limit_s`; true when the process ended (status filled in).
bool wait_at_most(Proc& p, double limit_s) {
  if (p.status >= 0) return true;
  const auto st = testing::wait_exit_for(p.pid, limit_s);
  if (st) p.status = *st;
  return st.has_value();
}

fs::path fresh_dir(const std::string& name) { return testing::temp_dir("train_cli_" + name); }

// 12 training + 12 validation clips of 32x32 (about a second to write).
fs::path make_dataset(const fs::path& root) {
  Proc p = start({"dataset", "synth", "--out", (root / "data").string(), "--per-class", "1",
                  "--val-per-class", "1", "--size", "32x32", "--min-frames", "12", "--max-frames", "14"},
                 {}, root / "synth.log");
  EXPECT_EQ(wait_for(p), 0) << p.output();
  return root / "data";
}

std::vector<std::string> train_args(const fs::path& data, const fs::path& out, int batch, int steps,
                                    int checkpoint_every = 1) {
  return {"--threads",
          "1",
          "train",
          "--data",
          data.string(),
          "--preset",
          "tiny",
          "--out",
          out.string(),
          "--steps",
          std::to_string(steps),
          "--batch",
          std::to_string(batch),
          "--seed",
          "9",
          "--no-dropout",
          "--log-every",
          "1",
          "--val-every",
          "2",
          "--checkpoint-every",
          std::to_string(checkpoint_every),
          "--keep",
          "10"};
}

std::vector<std::string> plus(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

double max_parameter_difference(const fs::path& a, const fs::path& b) {
  Checkpoint ca = load_checkpoint(a), cb = load_checkpoint(b);
  auto pa = ca.model->parameters(), pb = cb.model->parameters();
  EXPECT_EQ(pa.size(), pb.size());
  double d = 0;
  for (size_t i = 0; i < pa.size() && i < pb.size(); ++i)
    d = std::max(d, (pa[i] - pb[i]).abs().max().item<double>());
  return d;
}

bool port_taken(const Proc& p) { return p.output().find("ddress already in use") != std::string::npos; }

// Two ranks (rank 1 with its own, unused --out) and one process with their
// combined batch, all three started at once from the same dataset folder, so
// they race to build the one clip cache beside the run folders. Then both
// runs resume from their last checkpoint and go on.
TEST(TrainCli, TwoRanksFromADatasetMatchOneProcessWithTheCombinedBatchAndResume) {
  const fs::path root = fresh_dir("ddp");
  const fs::path data = make_dataset(root);
  const fs::path two = root / "runs" / "two", two_r1 = root / "runs" / "two-rank1",
                 one = root / "runs" / "one";
  auto run = [&](int steps, bool resume) {
    for (int attempt = 0; attempt < 3; ++attempt) {
      const std::string port = std::to_string(free_port());
      std::vector<std::string> extra = {"--world-size",  "2",  "--master-addr",  "127.0.0.1",
                                        "--master-port", port, "--dist-timeout", "60"};
      if (resume) extra.push_back("--resume");
      const std::string tag = std::to_string(steps);
      Proc r0 = start(plus(plus(train_args(data, two, 2, steps), extra), {"--rank", "0"}), {},
                      root / ("r0-" + tag + ".log"));
      Proc r1 = start(plus(plus(train_args(data, two_r1, 2, steps), extra), {"--rank", "1"}), {},
                      root / ("r1-" + tag + ".log"));
      Proc solo = start(plus(train_args(data, one, 4, steps),
                             resume ? std::vector<std::string>{"--resume"} : std::vector<std::string>{}),
                        {}, root / ("one-" + tag + ".log"));
      wait_for(r0);
      wait_for(r1);
      wait_for(solo);
      if ((r0.status != 0 || r1.status != 0) && (port_taken(r0) || port_taken(r1))) continue;
      ASSERT_EQ(r0.status, 0) << r0.output();
      ASSERT_EQ(r1.status, 0) << r1.output();
      ASSERT_EQ(solo.status, 0) << solo.output();
      if (resume) EXPECT_NE(r0.output().find("resuming"), std::string::npos) << r0.output();
      return;
    }
    FAIL() << "no free port in three attempts";
  };
  run(3, false);
  if (HasFatalFailure()) return;
  // One cache for everybody, complete, and no lock or temporary folder left.
  std::vector<std::string> in_cache;
  for (const auto& e : fs::directory_iterator(root / "runs" / "cache"))
    in_cache.push_back(e.path().filename().string());
  ASSERT_EQ(in_cache, std::vector<std::string>{"data-10x16"});
  // Only rank 0 wrote a run folder.
  EXPECT_FALSE(fs::exists(two_r1)) << "rank 1 wrote into its --out";
  EXPECT_TRUE(fs::exists(RunDir(two).metrics_path()));
  EXPECT_TRUE(fs::exists(RunDir(two).chart_path()));

  double d = max_parameter_difference(RunDir(two).checkpoint_path(3), RunDir(one).checkpoint_path(3));
  std::printf("after 3 steps: largest parameter difference %.3g\n", d);
  // Adam moves each weight by about lr = 1e-4 per step; the runs agree far below.
  EXPECT_LT(d, 2e-6);
  double moved = max_parameter_difference(RunDir(one).checkpoint_path(1), RunDir(one).checkpoint_path(3));
  EXPECT_GT(moved, 1e-5) << "training did not move the weights";

  run(6, true);
  if (HasFatalFailure()) return;
  EXPECT_FALSE(fs::exists(two_r1)) << "rank 1 wrote into its --out";
  d = max_parameter_difference(RunDir(two).checkpoint_path(6), RunDir(one).checkpoint_path(6));
  std::printf("after resuming to 6 steps: largest parameter difference %.3g\n", d);
  EXPECT_LT(d, 4e-6);
  // The resumed run logged each step once (the train records of both parts).
  int train_records = 0;
  for (const auto& r : read_metrics(RunDir(two).metrics_path())) train_records += r["kind"] == "train";
  EXPECT_EQ(train_records, 6);
  fs::remove_all(root);
}

// Ranks configured only by torchrun's variables; one is killed with SIGKILL
// in the middle of training, and the other stops within 30 s naming it.
// Then the same with rank 0 (the store's server) killed.
TEST(TrainCli, AKilledRankStopsTheOtherWithinSecondsNamingIt) {
  const fs::path root = fresh_dir("kill");
  const fs::path data = make_dataset(root);
  for (int victim : {1, 0}) {
    bool done = false;
    for (int attempt = 0; attempt < 3 && !done; ++attempt) {
      const std::string port = std::to_string(free_port());
      const fs::path out = root / ("run" + std::to_string(victim) + "-" + std::to_string(attempt));
      std::vector<Proc> ranks;
      for (int r = 0; r < 2; ++r)
        ranks.push_back(start(train_args(data, out, 2, 100000, 1000),
                              {"WORLD_SIZE=2", "RANK=" + std::to_string(r), "LOCAL_RANK=" + std::to_string(r),
                               "MASTER_ADDR=127.0.0.1", "MASTER_PORT=" + port},
                              out.string() + "-rank" + std::to_string(r) + ".log"));
      // Training is under way once rank 0 logged a few steps.
      const auto t0 = Clock::now();
      size_t logged = 0;
      while (logged < 3 && std::chrono::duration<double>(Clock::now() - t0).count() < 120) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        if (wait_at_most(ranks[0], 0) || wait_at_most(ranks[1], 0)) break;
        logged = read_metrics(RunDir(out).metrics_path()).size();
      }
      if (logged < 3) {
        for (auto& p : ranks)
          if (p.status < 0) ::kill(p.pid, SIGKILL), wait_for(p);
        if (port_taken(ranks[0]) || port_taken(ranks[1])) continue;
        FAIL() << "training did not start:\n" << ranks[0].output() << "\n" << ranks[1].output();
      }
      Proc& dead = ranks[victim];
      Proc& other = ranks[1 - victim];
      ASSERT_EQ(::kill(dead.pid, SIGKILL), 0);
      const auto killed = Clock::now();
      wait_for(dead);
      const bool ended = wait_at_most(other, 30);
      const double took = std::chrono::duration<double>(Clock::now() - killed).count();
      if (!ended) {
        ::kill(other.pid, SIGKILL);
        wait_for(other);
      }
      ASSERT_TRUE(ended) << "rank " << 1 - victim << " still runs 30 s after rank " << victim
                         << " was killed:\n"
                         << other.output();
      std::printf("rank %d killed: rank %d stopped %.1f s later\n", victim, 1 - victim, took);
      EXPECT_EQ(other.status, 1);
      const std::string log = other.output();
      EXPECT_NE(log.find("episodic train: error: "), std::string::npos) << log;
      if (victim == 1) EXPECT_NE(log.find("rank 1 of 2 stopped responding"), std::string::npos) << log;
      else EXPECT_NE(log.find("lost the connection to rank 0 of 2"), std::string::npos) << log;
      done = true;
    }
    ASSERT_TRUE(done) << "no free port in three attempts";
  }
  fs::remove_all(root);
}

// A rank that fails with an error stops the other at once with that error:
// rank 0 whose run folder already holds a run, then rank 1 with other clips.
TEST(TrainCli, AFailingRankPassesItsErrorToTheOthers) {
  const fs::path root = fresh_dir("fail");
  const fs::path data = make_dataset(root);
  const fs::path out = root / "run";
  fs::create_directories(out);
  write_file_atomic(RunDir(out).metrics_path(), "");
  for (int attempt = 0; attempt < 3; ++attempt) {
    const std::string port = std::to_string(free_port());
    std::vector<std::string> extra = {"--world-size", "2", "--master-port", port};
    Proc r0 = start(plus(plus(train_args(data, out, 2, 4), extra), {"--rank", "0"}), {}, root / "r0.log");
    Proc r1 = start(plus(plus(train_args(data, root / "elsewhere", 2, 4), extra), {"--rank", "1"}), {},
                    root / "r1.log");
    const auto t0 = Clock::now();
    wait_for(r0);
    wait_for(r1);
    const double took = std::chrono::duration<double>(Clock::now() - t0).count();
    if (port_taken(r0) || port_taken(r1)) continue;
    EXPECT_EQ(r0.status, 1) << r0.output();
    EXPECT_EQ(r1.status, 1) << r1.output();
    EXPECT_NE(r0.output().find("already holds a training run"), std::string::npos) << r0.output();
    EXPECT_NE(r1.output().find("rank 0 of 2 failed: '" + out.string() + "' already holds a training run"),
              std::string::npos)
        << r1.output();
    EXPECT_LT(took, 60) << "the ranks took " << took << " s to stop";
    break;
  }
  // Rank 1 has other clips than rank 0 (another dataset copy): both stop,
  // rank 0 with rank 1's error.
  Proc synth = start({"dataset", "synth", "--out", (root / "other").string(), "--per-class", "2",
                      "--val-per-class", "1", "--size", "32x32", "--min-frames", "12", "--max-frames", "14"},
                     {}, root / "synth2.log");
  ASSERT_EQ(wait_for(synth), 0) << synth.output();
  for (int attempt = 0; attempt < 3; ++attempt) {
    const std::string port = std::to_string(free_port());
    std::vector<std::string> extra = {"--world-size", "2", "--master-port", port};
    Proc r0 = start(plus(plus(train_args(data, root / "a" / "run", 2, 4), extra), {"--rank", "0"}), {},
                    root / "m0.log");
    Proc r1 = start(plus(plus(train_args(root / "other", root / "b" / "run", 2, 4), extra), {"--rank", "1"}),
                    {}, root / "m1.log");
    wait_for(r0);
    wait_for(r1);
    if (port_taken(r0) || port_taken(r1)) continue;
    EXPECT_EQ(r0.status, 1) << r0.output();
    EXPECT_EQ(r1.status, 1) << r1.output();
    EXPECT_NE(r0.output().find("rank 1 of 2 failed: rank 1 trains on other clips than rank 0"),
              std::string::npos)
        << r0.output();
    EXPECT_FALSE(fs::exists(RunDir(root / "a" / "run").metrics_path()));
    break;
  }
  // A flag that contradicts torchrun's variable is refused before anything starts.
  Proc bad = start(plus(train_args(data, root / "bad", 2, 4), {"--world-size", "3"}), {"WORLD_SIZE=2"},
                   root / "bad.log");
  EXPECT_EQ(wait_for(bad), 1);
  EXPECT_NE(bad.output().find("--world-size 3 disagrees with WORLD_SIZE=2"), std::string::npos)
      << bad.output();
  fs::remove_all(root);
}

// Under torchrun (static rendezvous) the launcher's agent serves the store at
// MASTER_ADDR:MASTER_PORT and sets TORCHELASTIC_USE_AGENT_STORE=True; the
// ranks, configured by the environment alone, must use that store (this
// test serves it, as the agent does) instead of serving one on rank 0.
TEST(TrainCli, UnderTorchrunRanksUseTheAgentsStoreAndTheEnvironment) {
  const fs::path root = fresh_dir("agent");
  const fs::path data = make_dataset(root);
  const fs::path out = root / "run";
  for (int attempt = 0; attempt < 3; ++attempt) {
    const int port = free_port();
    c10::intrusive_ptr<c10d::TCPStore> agent;
    try {
      c10d::TCPStoreOptions so;
      so.port = static_cast<uint16_t>(port);
      so.isServer = true;
      so.waitWorkers = false;
      so.timeout = std::chrono::seconds(60);
      agent = c10::make_intrusive<c10d::TCPStore>("127.0.0.1", so);
    } catch (const std::exception&) {
      continue;  // the port was taken meanwhile
    }
    std::vector<Proc> ranks;
    for (int r = 0; r < 2; ++r)
      ranks.push_back(start(train_args(data, out, 2, 2),
                            {"WORLD_SIZE=2", "RANK=" + std::to_string(r), "LOCAL_RANK=" + std::to_string(r),
                             "MASTER_ADDR=127.0.0.1", "MASTER_PORT=" + std::to_string(port),
                             "TORCHELASTIC_USE_AGENT_STORE=True", "TORCHELASTIC_RESTART_COUNT=0"},
                            root / ("rank" + std::to_string(r) + ".log")));
    for (auto& p : ranks) {
      const bool ended = wait_at_most(p, 120);
      if (!ended) ::kill(p.pid, SIGKILL), wait_for(p);
      EXPECT_EQ(p.status, 0) << p.output();
    }
    EXPECT_TRUE(fs::exists(RunDir(out).checkpoint_path(2)));
    // The ranks met in the agent's store, under this attempt's prefix.
    c10d::PrefixStore attempt0("/worker/attempt_0", agent);
    EXPECT_TRUE(attempt0.check({"episodic/done"}));
    EXPECT_EQ(attempt0.add("episodic/done", 0), 2);
    fs::remove_all(root);
    return;
  }
  FAIL() << "no free port in three attempts";
}

}  // namespace
}  // namespace episodic

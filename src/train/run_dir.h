// episodic/train/run_dir.h — the files of one training run (docs/training.md).
//
// Usage:
//   episodic::RunDir run("runs/x");
//   run.checkpoint_path(1200);            // runs/x/ckpt-00001200.pt
//   auto last = run.latest_checkpoint();  // std::optional<CheckpointFile>
//   run.prune_checkpoints(3);             // keep the newest 3
//
// Layout: run.json (the options the run was started with), metrics.jsonl,
// ckpt-<step, 8 digits>.pt (full training checkpoints, newest K kept),
// model.pt (the final weights, model only), training.png (the chart).
// Only files named like checkpoints are ever deleted, and only by
// prune_checkpoints().
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <vector>

namespace episodic {

struct CheckpointFile {
  int64_t step = 0;
  std::filesystem::path path;
};

class RunDir {
 public:
  explicit RunDir(std::filesystem::path dir) : dir_(std::move(dir)) {}
  const std::filesystem::path& dir() const { return dir_; }

  std::filesystem::path options_path() const { return dir_ / "run.json"; }
  std::filesystem::path metrics_path() const { return dir_ / "metrics.jsonl"; }
  std::filesystem::path model_path() const { return dir_ / "model.pt"; }
  std::filesystem::path chart_path() const { return dir_ / "training.png"; }
  std::filesystem::path checkpoint_path(int64_t step) const;

  /// Checkpoints in the folder, oldest step first (empty when none or no folder).
  std::vector<CheckpointFile> checkpoints() const;
  std::optional<CheckpointFile> latest_checkpoint() const;
  /// Deletes all but the newest `keep` checkpoints.
  void prune_checkpoints(int keep) const;

 private:
  std::filesystem::path dir_;
};

}  // namespace episodic

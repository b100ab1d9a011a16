// episodic/train/resume.h — whether a training run may start or continue in
// its run folder: the checks `episodic train` makes before it trains.
//
// Usage (what Trainer does before its first step):
//   check_run_dir(opt, run.latest_checkpoint(), fs::exists(run.metrics_path()));
//   // with opt.resume, after loading the newest checkpoint c:
//   check_resumable_model(path, options_to_json(c.options), options_to_json(wanted));
//   check_resumable(path, c.train_state_json, opt, data.describe());
//   check_checkpoint_step(path, c.step, latest->step);
//
// A resumed run continues exactly where the checkpoint stopped, so each check
// throws episodic::Error naming the checkpoint and the first difference, and
// says how to go on (the same setting, or another --out). Torch-free.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "train/run_dir.h"
#include "train/train_options.h"

namespace episodic {

/// The version of the training-state JSON inside checkpoints.
constexpr int64_t kTrainStateVersion = 1;

/// Without opt.resume the folder must hold no run (no checkpoint, no
/// metrics.jsonl); with it, a checkpoint to continue.
void check_run_dir(const TrainOptions& opt, const std::optional<CheckpointFile>& latest, bool has_metrics);

/// The checkpoint's model hyper-parameters (options_to_json) equal the run's:
/// the same preset name and every field.
void check_resumable_model(const std::string& ckpt_path, const std::string& have_options_json,
                           const std::string& want_options_json);

/// Checks that the training state of checkpoint `ckpt_path` can be continued
/// with `opt` on `data_desc` (TrainingData::describe()): version, recipe,
/// seed, global batch and training data.
void check_resumable(const std::string& ckpt_path, const std::string& train_state_json,
                     const TrainOptions& opt, const nlohmann::json& data_desc);

/// The first key whose value differs between two JSON objects ("" when equal).
std::string first_difference(const nlohmann::json& a, const nlohmann::json& b);

/// The step stored in a checkpoint equals the one in its file name.
void check_checkpoint_step(const std::string& ckpt_path, int64_t stored_step, int64_t named_step);

}  // namespace episodic

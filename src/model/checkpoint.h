// episodic/model/checkpoint.h — self-describing, versioned model files.
//
// Usage:
//   episodic::save_checkpoint("run/ckpt-000100.pt", model);         // atomic
//   episodic::Checkpoint c = episodic::load_checkpoint("run/ckpt-000100.pt");
//   episodic::CompositeModel m = c.model;   // options restored from the file
//
// Every checkpoint carries a format version, the model's hyper-parameters
// (ModelOptions as JSON), the weights, and optionally the training state
// (optimizer, step, RNG, data settings) that `episodic train --resume` needs.
// The format (a libtorch OutputArchive, readable from Python with
// torch.jit.load) is specified in docs/checkpoint-format.md.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <optional>
#include <string>

#include "model/composite_model.h"

namespace episodic {

constexpr int64_t kCheckpointVersion = 1;

struct Checkpoint {
  ModelOptions options;
  CompositeModel model{nullptr};
  /// Training state; empty archive/JSON in a model-only file.
  std::optional<torch::serialize::InputArchive> optimizer;  ///< for loading
  int64_t step = 0;
  std::string train_state_json;  ///< RNG, data settings, recipe... (owned by train/)
};

/// Writes model + options (+ optimizer archive, step, train_state_json when
/// given) atomically.
void save_checkpoint(const std::filesystem::path& path, CompositeModel& model,
                     const torch::optim::Optimizer* optimizer = nullptr, int64_t step = 0,
                     const std::string& train_state_json = "");

/// Reads a checkpoint; throws Error naming the file for a missing, truncated
/// or corrupt file, a wrong version, or options that do not build a model.
Checkpoint load_checkpoint(const std::filesystem::path& path, const torch::Device& device = torch::kCPU);

}  // namespace episodic

// episodic/train/train_options.h — everything `episodic train` can be told.
//
// Usage:
//   episodic::TrainOptions opt;                       // paper-era defaults
//   episodic::apply_config_file("run.json", opt);     // values from a config file
//   opt.schedule.steps = 2000;                        // flags override the file
//   episodic::validate(opt);                          // throws Error on a bad mix
//   double lr = episodic::learning_rate(opt.optim, step);
//
// A config file is one JSON object whose keys are the field names below (the
// nested groups "optim", "data", "schedule", "distributed" are objects with
// their own field names). Unknown keys are an error naming the file and key,
// so a typo never silently trains with a default. train_options_to_json()
// writes the same form, which is what a run records in RUN_DIR/run.json and in
// every checkpoint (docs/training.md).
//
// option_ref() and copy_option() reach a field by its config key, so a front
// end (the `train` command) binds its flags to the same names the config file
// uses, from one table, without writing each field again.
//
// This header does not include libtorch.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <variant>
#include <vector>

namespace episodic {

/// Adam and the learning-rate schedule (model.md, "Training").
struct OptimOptions {
  double lr = 1e-4;           ///< lr0
  double lr_decay = 8e-6;     ///< lr = lr0 · exp(−lr_decay · step); 0 = constant
  double beta1 = 0.9;         ///< Adam β1
  double beta2 = 0.999;       ///< Adam β2
  double eps = 1e-8;          ///< Adam ε
  double weight_decay = 0.0;  ///< L2 in Adam; the paper uses none
  double eta = 0.4;           ///< loss weight of the gradient-difference term
  /// > 0: before each Adam step the gradients (all parameters together) are
  /// scaled down to this global L2 norm when their norm is larger
  /// (torch::nn::utils::clip_grad_norm_). 0 = off, the paper's training.
  double clip_grad_norm = 0.0;
};

/// Where the clips come from and how the validation split is chosen.
struct DataOptions {
  /// A dataset folder (any layout load_dataset() reads). The clip cache is
  /// built from it first (a no-op when up to date), in `cache` when given,
  /// else in <parent of RUN_DIR>/cache/<dataset name>-<frames>x<size>.
  std::filesystem::path dataset;
  /// A clip cache folder (build_cache()); used as is when `dataset` is empty.
  std::filesystem::path cache;
  std::string dataset_format = "auto";  ///< DatasetOptions::format
  bool center_crop = false;             ///< CacheOptions::center_crop when building
  /// Validation clips come from the dataset's own "validation" split when it
  /// has one; otherwise this fraction of the clips is held out (chosen by
  /// `val_seed`, so the split does not depend on the training seed).
  double val_fraction = 0.05;
  uint64_t val_seed = 12345;
  int64_t val_max_clips = 256;  ///< at most this many validation clips are scored
  int loader_threads = 2;       ///< background threads that fill batches
  int prefetch_batches = 4;     ///< batches read ahead of the training step
};

/// How long to train and how often to report and save.
struct ScheduleOptions {
  int64_t steps = 0;                ///< stop at this step (0 = no limit from steps)
  double epochs = 0;                ///< stop after this many epochs (0 = no limit)
  double minutes = 0;               ///< stop after this many minutes of this process (0 = none)
  int64_t log_every = 25;           ///< training metrics line every N steps
  int64_t val_every = 500;          ///< validation every N steps (and at the end)
  int64_t checkpoint_every = 1000;  ///< checkpoint every N steps (and at the end)
  int keep_checkpoints = 3;         ///< keep the newest K checkpoints (≥ 1)
};

/// Data-parallel training across processes (c10d). The environment variables
/// torchrun sets (WORLD_SIZE, RANK, MASTER_ADDR, MASTER_PORT) fill what the
/// flags leave open, and a flag that disagrees with one is an error; see
/// distributed_from_env(). LOCAL_RANK picks the GPU (device_for_local_rank()).
struct DistributedOptions {
  int world_size = 1;
  int rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  /// "auto" (NCCL for CUDA when built with it, else Gloo), "gloo" or "nccl".
  std::string backend = "auto";
  /// How long the rendezvous waits for all ranks to start (--dist-timeout),
  /// and the longest any one collective may wait for a slow rank. A rank that
  /// dies is noticed within seconds anyway (peer_watch.h).
  double timeout_s = 300;
};

struct TrainOptions {
  std::string preset = "cpu-64";  ///< model preset (preset_names())
  std::filesystem::path out;      ///< RUN_DIR: checkpoints, metrics.jsonl, chart
  /// Training recipe: how a batch becomes inputs, targets and a loss. Recorded
  /// in every checkpoint; a resumed run must use the same one. recipe_names().
  std::string recipe = "paper";
  int64_t batch = 16;          ///< clips per step and process
  uint64_t seed = 1;           ///< data order, initial weights, dropout and noise
  std::string device = "cpu";  ///< "cpu" or "cuda" ("cuda:N")
  bool resume = false;         ///< continue the newest checkpoint in `out`
  /// Switches off dropout and latent noise (the model's hyper-parameters are
  /// changed accordingly and recorded). Makes data-parallel runs comparable
  /// sample by sample with a single-process run.
  bool no_dropout = false;
  /// A fresh run starts from these weights instead of random ones: a model
  /// or checkpoint file whose network is the preset's (every parameter and
  /// buffer by name and shape; dropout and noise may differ). Its optimiser
  /// state and step are not taken. Empty = random initial weights.
  std::filesystem::path init_from;
  /// Trains the decoders only: the encoder's weights stay as they start
  /// (those of init_from, which it then needs), and the optimiser never
  /// sees them. The latents a frozen encoder gives do not change (it still
  /// runs in training mode: its dropout and the latent noise stay on unless
  /// no_dropout).
  bool freeze_encoder = false;
  OptimOptions optim;
  DataOptions data;
  ScheduleOptions schedule;
  DistributedOptions distributed;
};

/// Reads a JSON config file into `opt` (only the keys it has). Throws Error
/// naming the file for unreadable JSON, an unknown key or a wrongly typed value.
void apply_config_file(const std::filesystem::path& path, TrainOptions& opt);
/// Same, from JSON text; `context` names the source in messages.
void apply_config_json(const std::string& json_text, const std::string& context, TrainOptions& opt);
/// The options as a JSON object text (every field; paths as strings).
std::string train_options_to_json(const TrainOptions& opt, int indent = 2);

/// The keys of every option, in table order ("preset", ..., "optim.lr", ...,
/// "data.cache", ..., "schedule.steps", ..., "distributed.rank", ...).
std::vector<std::string> option_keys();
/// A typed pointer to the field of `opt` behind `key` (a config key as in
/// option_keys()). Throws Error for an unknown key.
using OptionRef =
    std::variant<std::string*, std::filesystem::path*, bool*, int*, int64_t*, uint64_t*, double*>;
OptionRef option_ref(TrainOptions& opt, const std::string& key);
/// Copies the field behind `key` from `from` into `to`.
void copy_option(const std::string& key, const TrainOptions& from, TrainOptions& to);

/// Fills world size, rank, master address and port from WORLD_SIZE, RANK,
/// MASTER_ADDR, MASTER_PORT for each field whose flag was not given
/// (`*_given` false). Throws Error for a malformed variable, and for a flag
/// that was given with another value than its variable holds.
void distributed_from_env(DistributedOptions& d, bool world_size_given, bool rank_given, bool addr_given,
                          bool port_given);
/// "cuda" becomes "cuda:<LOCAL_RANK>" when LOCAL_RANK is set (one GPU per
/// process of a machine, as torchrun numbers them); any other device, or no
/// LOCAL_RANK, is returned as it is. Throws Error for a malformed LOCAL_RANK.
std::string device_for_local_rank(const std::string& device);

/// Checks ranges and combinations (an output folder, some stop condition,
/// rank < world size, …). Throws Error saying what to fix. Whether a data
/// source is given is checked where the data are opened (train()).
void validate(const TrainOptions& opt);

/// lr0 · exp(−lr_decay · step).
double learning_rate(const OptimOptions& o, int64_t step);

}  // namespace episodic

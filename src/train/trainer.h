// episodic/train/trainer.h — the training loop behind `episodic train`.
//
// Usage:
//   episodic::TrainOptions opt;  opt.preset = "cpu-64";  opt.out = "runs/x";
//   opt.data.dataset = "data/synth";  opt.schedule.minutes = 10;
//   episodic::TrainSummary s = episodic::train(opt);   // opens/builds the cache
//   // or, with clips already in hand:
//   episodic::TrainSummary s = episodic::train(opt, data);
//
// What one step does (every rank, in lockstep): take the step's batch from the
// BatchLoader; seed the torch generator with mix_seed(mix_seed(seed, step),
// rank) (dropout and latent noise of this step depend on nothing else); run
// the recipe; backward; average the gradients over the ranks; set
// lr = lr0·exp(−lr_decay·step); Adam step.
// Every `log_every` steps the mean training loss of the window goes to
// metrics.jsonl; every `val_every` steps (and at the end) the validation set
// is scored (loss parts, PSNR per frame position, mean-colour baseline);
// every `checkpoint_every` steps (at the end, and when SIGINT/SIGTERM or the
// time limit stops the run) a checkpoint is written atomically and only the
// newest `keep_checkpoints` are kept. Only rank 0 reads and writes RUN_DIR
// and prints; on resume it sends the checkpoint to the other ranks. With
// several ranks the rendezvous comes before the data are opened, and a rank
// that fails (or dies) stops the others within seconds (data_parallel.h).
//
// Resume contract: with `resume`, the newest checkpoint of RUN_DIR restores
// the weights, the Adam state and the step; the data order and the per-step
// RNG follow from (seed, step), so on the same device and thread count N
// steps + resume + N steps gives bit-identical parameters to 2N steps.
// A checkpoint of another preset or recipe, other hyper-parameters, other
// training data, another global batch or seed, a model-only file, a wrong
// training-state version or a damaged file is an Error naming the file and
// the difference.
// Files of RUN_DIR: see run_dir.h and docs/training.md.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "train/resume.h"
#include "train/train_options.h"
#include "train/training_data.h"

namespace episodic {

class StopSignal;
struct ModelOptions;


/// One validation pass (all ranks' clips together).
struct ValMetrics {
  int64_t step = 0;
  int64_t clips = 0;
  double loss = 0, loss_recon = 0, loss_pred = 0;  ///< means over clips
  /// PSNR in dB (util/psnr.h: 10·log10(1/MSE) of the clipped output, capped
  /// at kPsnrCap) per clip and frame, mean and std over clips, per frame position.
  std::vector<double> psnr_recon, psnr_recon_std;  ///< frames_in entries
  std::vector<double> psnr_pred, psnr_pred_std;    ///< frames_out entries
  /// A constant image of the per-channel mean colour of the input frames,
  /// scored against each of the frames_in + frames_out ground-truth frames.
  std::vector<double> psnr_baseline, psnr_baseline_std;
  /// The metrics.jsonl record ("kind": "val").
  nlohmann::json to_json() const;
};

struct TrainSummary {
  std::string preset;
  int64_t start_step = 0;    ///< step the run started (or resumed) at
  int64_t final_step = 0;    ///< step reached
  double minutes = 0;        ///< wall time of this call
  bool interrupted = false;  ///< stopped by SIGINT/SIGTERM (or StopSignal::request)
  /// The minutes cap (TrainSchedule::minutes) stopped training before the
  /// steps it was asked for (target_steps > final_step): the result is that
  /// of a shorter run. Logged, printed and recorded in metrics.jsonl as
  /// {"kind": "stop", "reason": "minutes", "step", "target_steps"}.
  bool time_capped = false;
  int64_t target_steps = 0;      ///< steps asked for (--steps / --epochs); 0 = none
  int64_t parameters = 0;        ///< number of model parameters
  double last_train_loss = NAN;  ///< mean of the last logged window
  std::optional<ValMetrics> last_val;
  std::filesystem::path checkpoint;  ///< the newest checkpoint written
  std::filesystem::path model;       ///< RUN_DIR/model.pt (weights only)
  std::filesystem::path chart;       ///< RUN_DIR/training.png (empty when not drawn)
};

struct TrainHooks {
  /// Stop flag to poll; when null, train() installs its own SIGINT/SIGTERM handler.
  StopSignal* stop = nullptr;
  /// Called on every rank after each step with the new step count.
  std::function<void(int64_t step)> after_step;
  /// No progress bar and no log lines (tests).
  bool quiet = false;
};

/// The model hyper-parameters a run trains: preset(opt.preset), with dropout
/// and latent noise set to 0 when opt.no_dropout.
ModelOptions training_model_options(const TrainOptions& opt);

/// Opens (building when needed) the training data named by `opt`, then trains.
TrainSummary train(const TrainOptions& opt, const TrainHooks& hooks = {});
/// Trains on `data`. Throws Error for bad options, a RUN_DIR that holds
/// another run (without `resume`), or a checkpoint that cannot be resumed.
TrainSummary train(const TrainOptions& opt, const TrainingData& data, const TrainHooks& hooks = {});

/// Values with `decimals` digits, separated by spaces ("17.65 17.64 …"):
/// how per-frame PSNR lines are printed.
std::string join_values(const std::vector<double>& values, int decimals);

}  // namespace episodic

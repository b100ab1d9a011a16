// episodic/eval/evaluation.h — `episodic eval retrieval` and `eval psnr` as
// library calls: from a checkpoint, a memory and a dataset to result files.
//
// Usage:
//   episodic::eval::RetrievalEvalOptions opt;
//   opt.model = "runs/a/model.pt";  opt.data = "runs/a/cache";  opt.baselines = "all";
//   opt.out_dir = "runs/a/report";
//   episodic::eval::RetrievalEvaluation e = episodic::eval::run_retrieval_evaluation(opt);
//   std::cout << e.result.table.to_markdown();
//
//   episodic::eval::PsnrEvalOptions p;  p.model = ...;  p.data = ...;  p.out_dir = ...;
//   episodic::eval::PsnrEvaluation q = episodic::eval::run_psnr_evaluation(p);
//
// Retrieval: the latents of the model (encoded from `data`) or of a memory
// (`memory`; matched to `data` by clip id when both are given), and the
// baselines named in `baselines`, all scored on the same seeded folds by
// eval/retrieval_run.h, which writes the files into `out_dir`. PSNR: the
// model's reconstruction and prediction PSNR per frame (eval/model_eval.h),
// written by eval/psnr_run.h. Design and file formats: docs/evaluation.md.
// Neither links the training code.
//
// Thread-safety: each call loads its own model; `threads` bounds the worker
// threads of the baselines.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>

#include <torch/torch.h>

#include "eval/clip_set.h"
#include "eval/psnr.h"
#include "eval/retrieval_run.h"
#include "viz/table.h"

namespace episodic::eval {

/// The clips evaluated and how the model runs; shared by both evaluations.
struct EvalInput {
  std::filesystem::path model;       ///< checkpoint (episodic train); empty = none
  std::filesystem::path data;        ///< clip cache folder or dataset root
  std::string split = "validation";  ///< labelled split ("" = every clip)
  std::string format = "auto";       ///< dataset layout when `data` is a root
  int size = 64;                     ///< frame size when decoding without a model
  int max_clips = 0;                 ///< seeded random subset of this many clips (0 = all)
  uint64_t seed = 1;                 ///< folds, subsets and baseline training
  int batch = 16;                    ///< clips per forward pass
  std::string device = "cpu";        ///< cpu or cuda[:N]
  int threads = 0;                   ///< worker threads of the baselines (0 = cores)
  std::filesystem::path out_dir;     ///< result files; empty = write nothing
};

struct RetrievalEvalOptions : EvalInput {
  std::filesystem::path memory;  ///< read latents from this memory instead of encoding
  /// "all" or a comma list of pixels, mean-frame, frame-diff, frame-diff-norm, sift-fv, stip-fv, lstm.
  std::string baselines;
  std::string lstm_split = "train";  ///< split the composite LSTM is trained on
  /// Folders of per-clip .npy [frames, D] features: for the composite LSTM
  /// instead of pixels, and for an extra CNN Fisher-vector row.
  std::filesystem::path lstm_features, cnn_features;
  int folds = 5, top = 3, pca = 200;
  double memory_fraction = 0.8;
  bool compat_map = false;  ///< the original code's off-by-one AP
  int pixel_size = 16, fisher_k = 32, fisher_pca = 64, sift_dense_step = 0;
  int lstm_hidden = 256, lstm_epochs = 30;
  /// Descriptor baselines also on the clips' own frames: a dataset root, read
  /// at baseline_size ("WxH" or "N" pixels); rows are labelled by the frames
  /// they read (the model's input, or the source frames).
  std::filesystem::path baseline_data;
  std::string baseline_size = "160x120";
};

struct RetrievalEvaluation {
  RetrievalRunResult result;
  RetrievalRunOptions options;  ///< as run (for retrieval_json)
};

/// Runs the retrieval evaluation. Throws episodic::Error for inconsistent
/// options (nothing to evaluate, --data missing), unreadable inputs, a memory
/// with fewer than 2 labelled episodes or episodes not among `data`'s clips.
RetrievalEvaluation run_retrieval_evaluation(const RetrievalEvalOptions& opt);

using PsnrEvalOptions = EvalInput;

struct PsnrEvaluation {
  PsnrResult result;
  viz::Table table;
  std::string data_description;
};

/// Runs the PSNR evaluation of `opt.model` on `opt.data` and writes psnr.md,
/// psnr.csv, psnr.json, psnr.png and psnr_examples.png into `opt.out_dir`.
PsnrEvaluation run_psnr_evaluation(const PsnrEvalOptions& opt);

/// A seeded random subset of `max_clips` clips of `set` (all when 0 or at
/// least the set's size), in the set's order.
std::unique_ptr<ClipSet> random_subset(const ClipSet& set, int max_clips, uint64_t seed);

}  // namespace episodic::eval

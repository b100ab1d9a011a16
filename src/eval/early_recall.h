// episodic/eval/early_recall.h — recall from the first part of a clip (early action recognition).
//
// Usage:
//   std::vector<episodic::eval::EarlyClip> clips = episodic::eval::read_early_clips(list, size, threads);
//   episodic::eval::EarlyRecallOptions opt;            // ρ = 0.1 … 1.0 and one still frame
//   auto r = episodic::eval::evaluate_early_recall(model, clips, opt);
//   episodic::eval::write_early_recall(r, opt, "runs/x/report");   // early.md/.csv/.json, early.png
//
// Protocol: the paper's retrieval protocol (eval/retrieval.h: the same
// seeded memory/query folds as `eval retrieval`, cosine similarity, P@1 and
// mAP@n, mean ± std over folds) with every memory entry a whole clip and the
// queries cut to their first ρ: a clip of T frames observed up to
// m = ceil(ρ·T) frames is sampled by the training rule over those m frames
// (frames_in + frames_out indices equally spaced, repeating frames when
// m is smaller), as `recall` samples a clip it is given; ρ = 1 is the whole
// clip. The still point is the first frame alone, repeated (the paper's
// still-image query). Methods:
//   * the model's latent, memory = whole-clip latents;
//   * the model's latent with prefix latents: each memory clip also stores
//     the latents of its first memory_prefixes (e.g. 0.3, 0.6) and a query's
//     similarity to it is the best over its latents — what storing prefix
//     latents with each episode would give;
//   * the frame-difference baseline (eval/pixel_baselines.h) on the same
//     query frames.
// Torch is used for the model only; thread-safe per call.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "data/clip_list.h"
#include "eval/folds.h"
#include "eval/retrieval.h"
#include "model/composite_model.h"
#include "video/clip.h"

namespace episodic::eval {

struct EarlyClip {
  std::string id;
  int label = 0;
  Clip frames;  ///< every frame [T, H, W, 3] at the model's size
};

/// Decodes every frame of the labelled clips (label_index >= 0) at size × size.
/// Unreadable clips are skipped and reported in `skipped` ("id: reason").
std::vector<EarlyClip> read_early_clips(const std::vector<ClipInfo>& clips, int size, int threads,
                                        std::vector<std::string>* skipped);

struct EarlyRecallOptions {
  std::vector<double> ratios = {0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0};
  bool still = true;
  std::vector<double> memory_prefixes = {0.3, 0.6};
  FoldOptions folds;
  int top = 3;
  int batch = 16;
  int pixel_size = 16;
};

struct EarlyRecallCurve {
  std::string method;
  std::vector<MeanStd> p1, map;  ///< one per point
};

struct EarlyRecallResult {
  std::vector<std::string> points;  ///< "one frame", "0.1", ..., "1.0"
  std::vector<double> x;            ///< 0 for the still frame, else ρ
  std::vector<EarlyRecallCurve> curves;
  ChanceLevel chance;
  int64_t clips = 0, classes = 0;
  std::string description;
};

/// The training rule on the first ρ of `c` (see above): n frames.
Clip observed_prefix(const Clip& c, double ratio, int n);

EarlyRecallResult evaluate_early_recall(CompositeModel& model, const std::vector<EarlyClip>& clips,
                                        const EarlyRecallOptions& opt);

/// The table (Markdown) of P@1 and mAP@n per point and method.
std::string early_recall_markdown(const EarlyRecallResult& r, const EarlyRecallOptions& opt);

/// early.md, early.csv, early.json and early.png (P@1 solid, mAP@n dashed,
/// against ρ; the still frame at ρ = 0) in `dir` (atomic writes), and the
/// report section sections/early-recall.json (eval/report.h), so that
/// `episodic report DIR` shows the table and the curve beside the others.
void write_early_recall(const EarlyRecallResult& r, const EarlyRecallOptions& opt,
                        const std::filesystem::path& dir);

}  // namespace episodic::eval

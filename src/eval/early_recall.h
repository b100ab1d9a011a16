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

#include <opencv2/core.hpp>

#include <filesystem>
#include <map>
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

// ---- Still frames, recalled by object (`eval still`) ----
//
// The paper's robot recalls from a still scene. A still frame holds no
// motion, so it cannot say which action an episode shows; what it can say is
// which objects are in the scene. Protocol: the folds above; every memory
// entry is a whole clip (its latent as `memorize` stores it, sampled by the
// training rule; for the pixel baselines its first frame); every query is the
// first frame of a query clip (the scene before the action), repeated to fill
// the encoder's input as `recall IMAGE` does. A match counts when the
// recalled episode shows the same manipulated object as the query clip (the
// first [something]), by the dataset's object names (read_clip_objects).
// Methods, all compared by cosine:
//   * the model's latent;
//   * raw pixels of the frame (pixel_size² RGB, eval/pixel_baselines.h);
//   * a colour histogram of the frame (HSV, 8 hue × 4 saturation × 4 value
//     bins, square-rooted: the Hellinger kernel).
// Every method sees the same frames (the model's input size).

/// Object names of a dataset's clips, clip id → name. From an episodic
/// synthetic dataset's truth (episodic-synth.json "object_names": the first,
/// the manipulated object; Error when the file predates the names); otherwise
/// from the 20BN-v2 annotation files (something-something-v2-{train,
/// validation}.json, "placeholders"[0], lower case, a leading "a ", "an " or
/// "the " dropped). `source` (optional) says which. Throws episodic::Error
/// naming the folder when it has neither.
std::map<std::string, std::string> read_clip_objects(const std::filesystem::path& root, std::string* source);

struct StillRecallOptions {
  FoldOptions folds;
  int top = 3;
  int batch = 16;
  int pixel_size = 16;
  int examples = 8;  ///< queries drawn in still.png
};

struct StillRecallRow {
  std::string method;
  MeanStd p1, map;
};

struct StillRecallResult {
  std::vector<StillRecallRow> rows;
  ChanceLevel chance;
  int64_t clips = 0, objects = 0;
  std::string description;
  /// Example queries (the first fold): query frame, then per method the
  /// first frame of its top match, and whether it is the same object.
  struct Example {
    cv::Mat query;
    std::vector<cv::Mat> matches;
    std::vector<bool> same;
  };
  std::vector<Example> examples;
};

/// `clips`: labels are object indices (read_clip_objects, any numbering).
StillRecallResult evaluate_still_recall(CompositeModel& model, const std::vector<EarlyClip>& clips,
                                        const StillRecallOptions& opt);
std::string still_recall_markdown(const StillRecallResult& r, const StillRecallOptions& opt);
/// still.md, still.csv, still.json, still.png (examples) and the report
/// section "still-recall" in `dir`.
void write_still_recall(const StillRecallResult& r, const StillRecallOptions& opt,
                        const std::filesystem::path& dir);

}  // namespace episodic::eval

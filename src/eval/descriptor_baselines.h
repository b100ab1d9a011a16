// episodic/eval/descriptor_baselines.h — the torch-free baselines of Table I, ready for the protocol.
//
// Usage:
//   episodic::eval::BaselineOptions opt;                 // all six, defaults
//   auto methods = episodic::eval::descriptor_baselines(clips, opt);
//   for (auto& m : methods) rows += episodic::eval::evaluate_method(m, labels, folds, ropt);
//
// Baselines (names for opt.names):
//   "pixels"      raw pixels of the concatenated input frames (raw and PCA)
//   "mean-frame"  the mean input frame (raw and PCA)
//   "frame-diff"  the differences of consecutive input frames (raw and PCA)
//   "frame-diff-norm"  the same after per-frame standardisation (the
//                 front end of the per-frame normalised recipes)
//   "sift-fv"     Fisher vectors of SIFT descriptors of 5 equidistant frames
//   "stip-fv"     Fisher vectors of Harris3D HOG/HOF descriptors
// Every clip is read once; features are extracted in parallel with a
// progress bar (extraction clips/s per baseline logged after it). Local
// descriptors are extracted once per clip and shared by every fold; Fisher
// vocabularies (and descriptor PCA) are fitted on each fold's memory split
// only, the folds side by side on `threads` threads (Method::prepare). A row's time is the extraction time (summed over
// threads, i.e. one-core seconds) plus vocabulary fitting, encoding and
// scoring. User-supplied per-frame features (e.g. CNN activations) enter
// through fisher_method_from_locals().
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "eval/clip_set.h"
#include "eval/fisher.h"
#include "eval/pixel_baselines.h"
#include "eval/retrieval.h"
#include "eval/sift_features.h"
#include "eval/stip_features.h"

namespace episodic::eval {

struct BaselineOptions {
  /// Which baselines; empty = all of descriptor_baseline_names().
  std::vector<std::string> names;
  PixelOptions pixel;
  SiftOptions sift;
  StipOptions stip;
  FisherOptions fisher;
  int threads = 0;  ///< feature extraction threads; 0 = number of cores
};

/// "pixels", "mean-frame", "frame-diff", "frame-diff-norm", "sift-fv", "stip-fv".
std::vector<std::string> descriptor_baseline_names();

/// Extracts the features of every clip of `clips` and returns one Method per
/// requested baseline. Throws episodic::Error for an unknown name.
std::vector<Method> descriptor_baselines(const ClipSet& clips, const BaselineOptions& opt);

/// A Fisher-vector method over given local descriptors (one [n_i, d] matrix
/// per clip): the vocabulary is fitted on each fold's memory clips.
Method fisher_method_from_locals(std::string name, std::shared_ptr<const std::vector<cv::Mat>> locals,
                                 const FisherOptions& fopt, int threads, double setup_seconds,
                                 std::string note = "");

}  // namespace episodic::eval

// episodic/eval/supervised_peers.h — what a user with class labels would pick
// instead of a labelled recipe: the two supervised peers of the recipe bench.
//
// Usage:
//   episodic::eval::PeerOptions opt;  opt.minutes = 10;        // the recipe's budget
//   eval::Method lda = episodic::eval::lda_peer(train, eval_clips, opt);
//   eval::PeerRun cnn = episodic::eval::cnn3d_peer(train, eval_clips, opt);
//   rows += evaluate_method(lda, labels, folds, ropt);  rows += evaluate_method(cnn.method, ...);
//
// Both read the training split's labels (as `motion-label` does) and the
// same frames the recipe trains on (`train`: the clips of the training split,
// at the model's input size), and give the evaluation clips a descriptor that
// the retrieval protocol scores like a latent (cosine, fold-independent):
//
// * lda_peer: the per-frame standardised frame differences of the input
//   frames (pixel_descriptor kNormDifferences at opt.size², the strongest
//   hand-made descriptor of docs/evaluation.md), reduced by a PCA fitted on
//   the training clips to min(N − classes, opt.lda_pca_dims) dimensions, then
//   OpenCV's cv::LDA fitted on the training labels: classes − 1 dimensions
//   (Fisherfaces, Belhumeur et al. 1997: the PCA makes the within-class
//   scatter invertible).
// * cnn3d_peer: a small 3-D CNN (Tran et al., C3D, ICCV 2015, in miniature)
//   on the standardised frame differences of the input frames
//   (standardise_frames, then frame t+1 − frame t, scaled by 4), three
//   Conv3d 3×3×3 + batch norm + ReLU blocks (32, 64, 128 channels, max
//   pooling after each), a 256-unit embedding and a linear classifier,
//   trained with cross-entropy and Adam (opt.lr) on random ±2 px shifts for
//   opt.minutes of wall-clock time (or opt.max_steps steps, whichever comes
//   first) on the calling threads. The descriptor is the embedding (eval
//   mode). Deterministic for a seed on one machine and thread count except
//   for the time cap.
//
// Neither is given more than the recipe: the same clips and labels, the same
// minutes, the same cores. Throws episodic::Error when `train` has fewer
// than two classes or its clips have fewer than opt.frames_in frames.
#pragma once

#include <cstdint>
#include <string>

#include "eval/clip_set.h"
#include "eval/retrieval.h"

namespace episodic::eval {

struct PeerOptions {
  int frames_in = 5;       ///< input frames both peers see
  int size = 16;           ///< LDA: side of the downsampled frame of the descriptor
  int lda_pca_dims = 256;  ///< LDA: at most this many PCA dimensions before the LDA
  double minutes = 10;     ///< 3-D CNN: training wall-clock budget
  int64_t max_steps = 0;   ///< 3-D CNN: step cap (0 = only the minutes)
  int64_t batch = 32;      ///< 3-D CNN: clips per step
  double lr = 1e-3;        ///< 3-D CNN: Adam learning rate
  uint64_t seed = 1;       ///< 3-D CNN: initialisation, batch order, shifts
  bool progress = true;    ///< 3-D CNN: a progress bar on stderr
};

/// Standardised frame differences + PCA + LDA fitted on `train`'s labels;
/// the method describes `eval` ([eval.size(), classes − 1] CV_32F).
Method lda_peer(const ClipSet& train, const ClipSet& eval, const PeerOptions& opt);

/// A trained 3-D CNN peer: its method (describing `eval`) and what it cost.
struct PeerRun {
  Method method;
  double minutes = 0;         ///< training wall-clock time
  int64_t steps = 0;          ///< optimiser steps taken
  double train_accuracy = 0;  ///< on the training clips, eval mode, after training
};

PeerRun cnn3d_peer(const ClipSet& train, const ClipSet& eval, const PeerOptions& opt);

}  // namespace episodic::eval

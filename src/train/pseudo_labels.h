// episodic/train/pseudo_labels.h — classes for a recipe that has no labels:
// clusters of the training clips' motion, found without reading any label.
//
// Usage:
//   torch::Tensor d = episodic::motion_descriptors(clips);        // [N, D], unit rows
//   auto nb = episodic::mutual_neighbours(d, 3);                  // nb[i]: i's mutual top-3
//
// A robot's own recordings carry no class labels, yet the supervised
// contrastive term that makes the latent group clips of one action (Khosla et
// al. 2020; `motion-label`) needs classes. These are pseudo-classes in the
// manner of DeepCluster (Caron et al., ECCV 2018): the training clips grouped
// by the hand-made motion descriptor a user would otherwise match with
// (per-frame standardised frame differences, the `frame-diff-norm` baseline of
// docs/evaluation.md), so the network is trained to bring together what that
// descriptor finds alike, and its augmentations (background erasing, zoom,
// shift, colour; recipe.h contrastive_view) add the invariances the
// descriptor lacks. Nothing here reads a label. Deterministic for a seed on
// every platform (CPU float64 arithmetic, splitmix64 draws).
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace episodic {

/// Per-frame standardised frame differences of clips [N, T, C, H, W] float32
/// in [0, 1] (T ≥ 2; H, W multiples of H / `size`): each frame area-averaged
/// to `size`×`size`, brought to the clip's average exposure
/// (standardise_frames), then the T − 1 differences of consecutive frames,
/// flattened and scaled to unit length. → [N, (T−1)·C·size²] float32 on CPU.
/// A clip without motion (a row of norm below 1e-4) gives a zero row.
torch::Tensor motion_descriptors(const torch::Tensor& clips, int64_t size = 16);

/// Mutual nearest neighbours of rows `x` [N, D] by cosine: for each row i the
/// rows j ≠ i such that j is among i's k most similar rows and i among j's,
/// most similar first. The positives of
/// co-training (CoCLR, Han et al., NeurIPS 2020), which mines them from a
/// second view of the video (there optical flow, here the motion
/// descriptor): mutual pairs are about twice as often of one class as either
/// a plain nearest neighbour or a k-means cluster (docs/recipes.md). Zero rows
/// have none. Computed in blocks of rows, so memory is O(N·k + block·N).
std::vector<std::vector<int64_t>> mutual_neighbours(const torch::Tensor& x, int64_t k);

}  // namespace episodic

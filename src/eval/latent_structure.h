// episodic/eval/latent_structure.h — how classes sit in latent space (paper Fig. 5).
//
// Usage:
//   auto s = episodic::eval::class_similarity(latents, labels, num_classes);
//   s.matrix;            // [C, C] CV_64F mean pairwise cosine similarity
//   s.mean_diagonal - s.mean_off_diagonal;   // the separation
//
// matrix(a, b) = mean of cos(x_i, x_j) over i in class a, j in class b; on the
// diagonal over pairs i ≠ j (self-similarity excluded). Computed from the
// class sums of the unit vectors, so it is O(N·D + C²·D). A class with no
// member (or, on the diagonal, a single member) gives NaN in its cells, and
// NaN cells are left out of the means. All-zero rows count as similarity 0.
#pragma once

#include <opencv2/core.hpp>

#include <vector>

namespace episodic::eval {

struct ClassSimilarity {
  cv::Mat matrix;                ///< [C, C] CV_64F
  std::vector<int64_t> counts;   ///< members per class
  double mean_diagonal = 0;      ///< mean over classes of matrix(c, c)
  double mean_off_diagonal = 0;  ///< mean over a ≠ b of matrix(a, b)
  double separation() const { return mean_diagonal - mean_off_diagonal; }
};

/// x: [N, D] (CV_32F or CV_64F); labels in [0, num_classes). Throws
/// episodic::Error for a label outside that range or a size mismatch.
ClassSimilarity class_similarity(const cv::Mat& x, const std::vector<int>& labels, int num_classes);

}  // namespace episodic::eval

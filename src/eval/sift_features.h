// episodic/eval/sift_features.h — SIFT descriptors of a clip's equidistant frames.
//
// Usage:
//   episodic::eval::SiftOptions opt;                       // 5 frames of the input
//   cv::Mat d = episodic::eval::sift_descriptors(clip, opt);   // [n, 128] CV_32F
//
// OpenCV's SIFT (features2d) on opt.frames equidistant frames of the first
// opt.frames_in frames (grey), at most opt.max_keypoints per frame. With
// opt.dense_step > 0 descriptors are computed on a regular grid (step and
// size in pixels) instead of detected keypoints — useful on small frames
// where the detector finds little. The descriptors feed a Fisher encoder.
// Torch-free; thread-safe.
#pragma once

#include <opencv2/core.hpp>

#include "video/clip.h"

namespace episodic::eval {

struct SiftOptions {
  int frames_in = 5;                 ///< frames of the clip the encoder sees
  int frames = 5;                    ///< equidistant frames described among them
  int max_keypoints = 200;           ///< per frame (detector mode)
  int dense_step = 0;                ///< > 0: dense grid with this step instead of the detector
  double contrast_threshold = 0.04;  ///< SIFT detector contrast threshold
};

cv::Mat sift_descriptors(const Clip& clip, const SiftOptions& opt);

}  // namespace episodic::eval

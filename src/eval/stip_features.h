// episodic/eval/stip_features.h — space-time interest points with HOG/HOF descriptors.
//
// Usage:
//   episodic::eval::StipOptions opt;
//   std::vector<episodic::eval::InterestPoint> pts;
//   cv::Mat d = episodic::eval::stip_descriptors(clip, opt, &pts);   // [n, 162] CV_32F
//
// Detector (Laptev 2005, "Harris3D"): the grey input frames are smoothed
// with a Gaussian of spatial variance σ² and temporal variance τ², at each
// of the (σ², τ²) scale pairs given; the space-time second-moment matrix μ of
// the gradient (Lx, Ly, Lt) is integrated with a Gaussian of s·σ², s·τ²; the
// response is H = det(μ) − k·trace(μ)³; interest points are local maxima of
// H over 3×3×3 neighbours above a threshold relative to the clip's largest
// response at that scale. Strongest opt.max_points points are kept.
//
// Descriptor (Laptev et al. 2008): the space-time patch of half-size
// 9σ × 9σ × 4τ around a point (clipped to the clip) is divided into a 3×3×2
// grid; each cell holds a 4-bin histogram of (unsigned) gradient orientation
// weighted by magnitude (HOG, 72 values) and a 5-bin histogram of optical
// flow direction weighted by magnitude plus a "no motion" bin (HOF, 90
// values; Farnebäck flow between consecutive frames). HOG and HOF are each
// L2-normalised and concatenated. Torch-free; thread-safe.
#pragma once

#include <opencv2/core.hpp>

#include <vector>

#include "video/clip.h"

namespace episodic::eval {

struct StipOptions {
  int frames_in = 5;                        ///< frames of the clip the encoder sees
  std::vector<double> sigma2 = {4.0, 8.0};  ///< spatial scales σ² (pixels²)
  std::vector<double> tau2 = {2.0, 4.0};    ///< temporal scales τ² (frames²)
  double integration = 2.0;                 ///< s: integration scale factor
  double k = 0.005;                         ///< Harris constant
  double relative_threshold = 1e-3;         ///< H > this · max H (per scale pair)
  int max_points = 200;                     ///< strongest points kept per clip
  double min_flow = 0.05;                   ///< |flow| below this counts as "no motion" (pixels)
};

struct InterestPoint {
  float x = 0, y = 0;  ///< pixel position
  int t = 0;           ///< frame index within the input frames
  double sigma2 = 0, tau2 = 0;
  double response = 0;  ///< H
};

/// frames: grey CV_32F images in [0,1], all the same size. Points sorted by
/// decreasing response.
std::vector<InterestPoint> harris3d(const std::vector<cv::Mat>& frames, const StipOptions& opt);

/// HOG (72) + HOF (90) descriptors of the detected points: [n, 162] CV_32F.
cv::Mat stip_descriptors(const Clip& clip, const StipOptions& opt,
                         std::vector<InterestPoint>* points = nullptr);

constexpr int kStipHogSize = 72, kStipHofSize = 90;

}  // namespace episodic::eval

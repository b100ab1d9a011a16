// episodic/robot/camera_motion.h — the camera's own motion in a video, so
// that the object's motion can be told from a hand-held or panning camera.
//
// Usage:
//   std::vector<cv::Mat> gray = ...;   // CV_8UC1, one size
//   episodic::robot::CameraMotion cam = episodic::robot::estimate_camera_motion(gray);
//   cv::Point2d p0 = episodic::robot::apply(cam.to_first[t], p);   // frame t -> frame 0
//   std::vector<cv::Mat> still = episodic::robot::stabilise(frames, cam);
//
// Method: the strongest corners of frame t-1 (cv::goodFeaturesToTrack) and
// points on a regular grid (a textured object would own most of the
// strongest corners; the background covers most of the grid) are followed
// into frame t by pyramidal Lucas-Kanade (cv::calcOpticalFlowPyrLK, checked
// forwards and backwards; points on plain areas fail the check); cv::estimateAffinePartial2D with RANSAC fits the
// similarity (shift, rotation, uniform scale) that most of them share: the
// background, when the moving object and the hand cover less of the view
// than the rest. Points inside `exclude` boxes (a moving object already
// found) are left out. The frame-to-frame similarities are chained into
// `to_first[t]`, which maps a pixel of frame t to the pixel of frame 0 that
// shows the same point of the world (pixel centres at integer coordinates,
// x right, y down). Where too few points agree (a blank wall, a blur), or
// they gather in a part of the view (an object's texture over a plain
// table), the step is taken as no motion and `reliable[t]` is false.
//
// Thread-safety: pure functions of their inputs.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

namespace episodic::robot {

struct CameraMotionOptions {
  /// Corners looked for per frame (cv::goodFeaturesToTrack), besides the grid.
  int max_corners = 400;
  /// Smallest corner quality relative to the best.
  double quality = 0.005;
  /// Least distance between corners, pixels.
  int min_distance = 5;
  /// And points on a grid of about grid x grid over the view, where the
  /// smaller eigenvalue of the structure tensor is at least grid_texture x
  /// the frame's largest (texture to follow).
  int grid = 24;
  double grid_texture = 0.02;
  /// RANSAC inlier distance, pixels.
  double ransac_px = 1.0;
  /// A step is trusted when at least this many points agree.
  int min_inliers = 12;
  /// The agreeing points must spread over at least this fraction of the
  /// view's width and height; else (a textured object over a plain table
  /// would agree on its own motion) the step is taken as no motion.
  double min_spread = 0.5;
  /// Below this median shift (pixels per frame) and rotation the camera is
  /// taken to stand still for the step (keeps a static camera exactly still).
  double still_px = 0.08;
  /// A camera whose view moves by less than this in all (pixels) is taken
  /// to stand still: the steps picked up noise.
  double min_shift_px = 1.0;
};

struct CameraMotion {
  /// [T] 2x3 similarity: frame t pixel -> frame 0 pixel; to_first[0] = identity.
  std::vector<cv::Matx23d> to_first;
  /// [T] whether the step from frame t-1 to t was measured (true for t = 0).
  std::vector<bool> reliable;
  /// Largest displacement of the frame's centre from frame 0, pixels.
  double max_shift_px = 0;
  /// True when the camera moved (0 shift when it moved less than
  /// CameraMotionOptions::min_shift_px in all).
  bool moving() const { return max_shift_px > 0.5; }
};

/// gray: >= 1 frames, CV_8UC1, one size. exclude: empty, or [T] boxes (in
/// each frame's pixels) whose points are not background. Throws
/// episodic::Error for frames of different sizes or types.
CameraMotion estimate_camera_motion(const std::vector<cv::Mat>& gray,
                                    const std::vector<cv::Rect>& exclude = {},
                                    const CameraMotionOptions& opt = {});

/// The frames warped into frame 0's view (bilinear); pixels that frame t does
/// not see are frame 0's, so that the uncovered border is the same in every
/// frame. frames: [T] images of one size and type.
std::vector<cv::Mat> stabilise(const std::vector<cv::Mat>& frames, const CameraMotion& motion);

/// m applied to p.
cv::Point2d apply(const cv::Matx23d& m, cv::Point2d p);
/// The inverse of a 2x3 similarity (or any invertible affine map).
cv::Matx23d invert(const cv::Matx23d& m);
/// a after b: x -> a(b(x)).
cv::Matx23d compose(const cv::Matx23d& a, const cv::Matx23d& b);
/// Rotation (degrees, positive = clockwise on screen, y down) and uniform
/// scale of a similarity.
double rotation_deg(const cv::Matx23d& m);
double scale_of(const cv::Matx23d& m);

}  // namespace episodic::robot

// episodic/robot/camera_motion.h — the camera's own motion in a video, so
// that the object's motion can be told from a hand-held or panning camera.
//
// Usage:
//   std::vector<cv::Mat> gray = ...;   // CV_8UC1, one size
//   episodic::robot::CameraMotion cam = episodic::robot::estimate_camera_motion(gray);
//   cv::Point2d p0 = episodic::robot::apply(cam.to_first[t], p);   // frame t -> frame 0
//   std::vector<cv::Mat> still = episodic::robot::stabilise(frames, cam);
//
// Method: corners (cv::goodFeaturesToTrack) of frame t-1 are followed into
// frame t by pyramidal Lucas-Kanade (cv::calcOpticalFlowPyrLK, checked
// forwards and backwards); cv::estimateAffinePartial2D with RANSAC fits the
// similarity (shift, rotation, uniform scale) that most of them share: the
// background, when the moving object and the hand cover less of the view
// than the rest. Points inside `exclude` boxes (a moving object already
// found) are left out. The frame-to-frame similarities are chained into
// `to_first[t]`, which maps a pixel of frame t to the pixel of frame 0 that
// shows the same point of the world (pixel centres at integer coordinates,
// x right, y down). Where too few points agree (a blank wall, a blur) the
// step is taken as no motion and `reliable[t]` is false.
//
// Thread-safety: pure functions of their inputs.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

namespace episodic::robot {

struct CameraMotionOptions {
  /// Corners looked for per frame (more: steadier, slower).
  int max_corners = 400;
  /// Smallest corner quality relative to the best (cv::goodFeaturesToTrack).
  double quality = 0.005;
  /// Least distance between corners, pixels.
  int min_distance = 5;
  /// RANSAC inlier distance, pixels.
  double ransac_px = 1.0;
  /// A step is trusted when at least this many points agree.
  int min_inliers = 12;
  /// Below this median shift (pixels per frame) and rotation the camera is
  /// taken to stand still for the step (keeps a static camera exactly still).
  double still_px = 0.08;
};

struct CameraMotion {
  /// [T] 2x3 similarity: frame t pixel -> frame 0 pixel; to_first[0] = identity.
  std::vector<cv::Matx23d> to_first;
  /// [T] whether the step from frame t-1 to t was measured (true for t = 0).
  std::vector<bool> reliable;
  /// Largest displacement of the frame's centre from frame 0, pixels.
  double max_shift_px = 0;
  /// True when the camera moved (max_shift_px above half a pixel).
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

// episodic/robot/motion_plan.h — from a recalled episode's video to a motion
// for the object in the current scene (the paper's robot pilot, Sec. IV-E).
//
// Usage:
//   auto episode = episodic::read_all_frames(match.source, ro);
//   cv::Mat scene = cv::imread("scene.png");
//   episodic::robot::MotionPlan plan = episodic::robot::plan_motion(
//       episode, scene.size(), /*scene_object=*/{64, 80});
//   plan.adapted   // t, x, y in scene pixels, starting at the object
//
// Steps:
//  1. the moving object's trajectory in the episode (object_trajectory.h);
//  2. the demonstration: its points with confidence >= min_confidence, in
//     four dimensions: x, y (the `world` centre: camera motion removed),
//     relative depth z = 1 / scale (1 at the demonstration's start, < 1
//     nearer the camera) and the in-plane angle (degrees, clockwise on
//     screen positive; 0 at the start),
//     smoothed by a centred moving average, rests at the start and end cut
//     (the robot should not wait), times from 0; then scaled from the
//     episode's pixels to the scene's (x by scene width / episode width, y by
//     the heights), so a displacement of a third of the image stays a third;
//  3. a 4-D DMP learnt from it (dmp.h);
//  4. rolled out from the scene object's pose (its position, z = 1, angle 0)
//     to that pose plus the demonstrated (scaled) displacement from the
//     object's first to its last pose (rests included): x, y added, z
//     multiplied, the angle added, with the demonstration's duration (or
//     `duration`) at the episode's frame interval (or `dt`);
//  5. in metres when a table distance is given (CameraModel): the object's
//     distance at the start is `table_distance`, z scales it, and the pinhole
//     model (fx, fy, cx, cy; defaults: fx = fy = scene width, the centre)
//     gives X = (x - cx) Z / fx, Y = (y - cy) Z / fy in the camera frame
//     (OpenCV's: X right, Y down, Z forward along the optical axis).
// Image positions: scene pixels, origin at the top-left pixel's centre, x
// right, y down. A tracker without pose (kBlob) gives z = 1 and angle 0.
#pragma once

#include <optional>

#include <opencv2/core.hpp>

#include "robot/dmp.h"
#include "video/frame_sequence.h"
#include "robot/object_trajectory.h"

namespace episodic::robot {

/// The scene camera, for a plan in metres. Unset intrinsics take the
/// defaults named in the header comment.
struct CameraModel {
  std::optional<double> fx, fy, cx, cy;  ///< pixels of the scene image
  /// Distance from the camera to the object at the start, metres; unset =
  /// no metric plan (pixels and relative depth only).
  std::optional<double> table_distance;
};

struct PlanOptions {
  TrajectoryOptions trajectory;
  CameraModel camera;
  DmpOptions dmp;
  /// Trajectory points below this confidence are left out of the demonstration.
  double min_confidence = 0.25;
  /// Centred moving-average window (points) applied to the demonstration; 1 = none.
  int smooth_window = 5;
  /// Cut leading and trailing frames where the object stays within
  /// `rest_fraction` of its total travel from its first / last position.
  bool trim_rest = true;
  double rest_fraction = 0.02;
  /// Output sample spacing in seconds (0 = the episode's frame interval).
  double dt = 0.0;
  /// Duration of the adapted motion in seconds (0 = the demonstration's).
  double duration = 0.0;
};

struct MotionPlan {
  /// The object's path in the episode (episode frame pixels, every frame).
  ObjectTrajectory extracted;
  /// What the DMP learnt from: t [T], (x, y, z, angle) [T, 4]; x, y in
  /// episode pixels (first frame's view), z relative depth, angle degrees.
  TimedPath demonstration;
  /// The adapted motion: t [T'], (x, y, z, angle) [T', 4]; x, y in scene
  /// pixels, z relative depth (1 at the start), angle degrees (0 at the start).
  TimedPath adapted;
  /// With CameraModel::table_distance: t [T'], (X, Y, Z) [T', 3] metres in
  /// the camera frame; else empty (dims 0).
  TimedPath metric;
  /// The intrinsics used for `metric` (defaults filled in).
  double fx = 0, fy = 0, cx = 0, cy = 0, table_distance = 0;
  /// Episode frame at which the demonstration starts (its t = 0).
  int first_frame = 0;
  /// Scene start (the object) and goal (start + scaled displacement).
  cv::Point2d scene_start, scene_goal;
  /// Demonstrated change of relative depth (last / first: < 1 nearer) and
  /// of the angle (degrees), the goal's z and angle.
  double depth_ratio = 1, angle_change_deg = 0;
  /// Demonstrated displacement, in episode pixels and scaled to the scene.
  cv::Point2d episode_displacement, scene_displacement;
  /// Scene pixels per episode pixel, in x and y.
  double scale_x = 1, scale_y = 1;
  /// The DMP's time constant (the demonstration's duration) and phase decay.
  double dmp_duration = 0, dmp_alpha_x = 0;
  int dmp_basis_functions = 0;
};

/// Plans the motion. episode: every frame of the recalled episode (>= 2);
/// scene_size: the scene image's size; scene_object: where the object to
/// move is in it (pixels). Throws episodic::Error when the episode shows no
/// moving object or too few reliable trajectory points (< 3) to learn from.
MotionPlan plan_motion(const FrameSequence& episode, cv::Size scene_size, cv::Point2d scene_object,
                       const PlanOptions& opt = {});

/// The same from a trajectory already extracted (episode fps = its fps).
MotionPlan plan_motion(const ObjectTrajectory& extracted, cv::Size scene_size, cv::Point2d scene_object,
                       const PlanOptions& opt = {});

}  // namespace episodic::robot

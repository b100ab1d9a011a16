// episodic/robot/object_trajectory.h — the image-space path of the object
// that moves in a video, without a detector trained for the object.
//
// Usage:
//   auto seq = episodic::read_all_frames("episode.mp4");
//   // default: --tracker flow (camera motion removed, object pose followed)
//   episodic::robot::ObjectTrajectory tr =
//       episodic::robot::extract_object_trajectory(seq.frames, seq.fps);
//   for (const auto& p : tr.points)   // one per frame
//     std::printf("%.3f s: (%.1f, %.1f) conf %.2f\n", p.t, p.center.x, p.center.y,
//                 p.confidence);
//
// Two trackers (TrajectoryOptions::tracker; docs/robot.md has the details):
//  * kFlow (the default, for real footage): the camera's own motion is
//    measured on the background (robot/camera_motion.h) and removed; the
//    blob method below runs on the stabilised frames; then the object's
//    in-plane rotation and scale are followed from frame to frame by a
//    similarity fitted with RANSAC to the dense optical flow
//    (cv::DISOpticalFlow) inside the object's region, and the scale gives the
//    relative depth. Points carry `world` (camera motion removed), `scale`
//    and `angle_deg`.
//  * kBlob (`--tracker blob`, for a static camera): the method below on the
//    frames as they are; `world` = `center`, no pose (scale 1, angle 0).
//
// The blob method:
//  1. background: the per-pixel temporal median of the frames (a static
//     camera is assumed); objects that stay still, distractors included, are
//     part of it and never become candidates;
//  2. foreground: colour difference to the background above a threshold that
//     adapts to the video's noise, cleaned by a morphological opening; parts
//     closer than `group_px` form one blob (a rotating object leaves separate
//     corners in the foreground), blobs below `min_area_frac` are noise;
//  3. blobs are linked into tracks over time; the manipulated object is the
//     track that moves most and is seen longest, a track whose blobs touch
//     the frame's edge (an arm reaching in) counting a fiftieth;
//  4. the background is estimated again with that object's boxes left out
//     (so an object that rests where it started does not leave a "ghost"),
//     and steps 2-3 are repeated once;
//  5. where the object's colours set it apart (most of its foreground pixels
//     and under 1 % of the other pixels fall in "object" colours of an
//     8x8x8 BGR histogram ratio), it is detected per frame as the
//     object-coloured blob near its previous position: this finds it also
//     where it covers the same pixels for most of the video (rests, grows
//     towards the camera, turns in place) and background subtraction sees
//     only a part of it; otherwise the track's foreground blobs are used,
//     those with an implausible area left out;
//  6. frames where the object is not detected reliably (paused and too faint,
//     occluded, merged with another blob) are filled by an OpenCV CSRT
//     tracker started from the nearest reliable detection (backwards for a gap
//     at the start); a gap between two detections where the tracker does not
//     end near the detection after it (it locked onto an occluder) is
//     interpolated between them instead; where the tracker fails at an end of
//     the video the last position is held with confidence 0.
// Coordinates are pixels of the given frames, origin at the top-left corner,
// x to the right, y down.
//
// Thread-safety: a pure function of its inputs; safe to call concurrently.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace episodic::robot {

/// How the moving object is found and followed. Sizes in pixels refer to the
/// frames after the downscale to `max_side`.
/// Which algorithm follows the object (see the header comment).
enum class Tracker {
  kFlow,  ///< camera stabilised, blob on the stabilised frames, pose by DIS flow
  kBlob,  ///< median background, blobs, colour model, CSRT gaps (static camera)
};
const char* to_string(Tracker t);
/// "flow" or "blob"; throws episodic::Error naming the text otherwise.
Tracker parse_tracker(const std::string& text);

struct TrajectoryOptions {
  /// The algorithm; kFlow removes camera motion and measures rotation and scale.
  Tracker tracker = Tracker::kFlow;
  /// Frames are processed at this longer side at most (area downscale);
  /// results are reported in the given frames' pixels. 0 = native size.
  int max_side = 320;
  /// Frames used for the median background (evenly spaced); more is steadier
  /// and slower.
  int background_samples = 64;
  /// Smallest colour difference (max over B,G,R, 0-255) counted as foreground.
  double diff_threshold = 24.0;
  /// The threshold is raised to noise_factor x the median colour difference
  /// of the frames (a noisy or compressed video has a larger one).
  double noise_factor = 4.0;
  /// Foreground parts closer than this belong to one blob.
  int group_px = 4;
  /// Blobs smaller than this fraction of the frame area are ignored.
  double min_area_frac = 0.002;
  /// A blob continues a track when its centroid is within this fraction of
  /// the frame diagonal of the track's last centroid (per frame of gap).
  double max_jump_frac = 0.12;
  /// A track may miss at most this many frames in a row.
  int max_gap = 8;
  /// A detection whose area is outside [1/area_ratio, area_ratio] x the
  /// track's median area is not trusted (merged with something, half hidden)
  /// and that frame is filled by the tracker instead.
  double area_ratio = 2.5;
  /// Detect the object by its colours where they set it apart from the
  /// background (step 5 below); off = foreground blobs only.
  bool use_colour_model = true;
  /// Re-estimate the background without the object (step 4).
  bool refine_background = true;
  /// A blob that touches the frame's edge (an arm holding the object) is
  /// cut to its thick part, the object, where one stands apart (an opening by
  /// 0.6 x its largest inscribed radius). kFlow turns this on; kBlob keeps
  /// today's behaviour unless set.
  bool trim_arms = false;
  /// Fill gaps with the CSRT tracker (step 6); off = hold the last position.
  bool use_tracker = true;
  /// Show a progress bar on stderr (util/progress.h) over the passes.
  bool progress = false;
};

/// How a point of the trajectory was obtained.
enum class PointSource {
  kDetected,      ///< from the object's foreground blob in this frame
  kTracked,       ///< from the tracker across a gap in the detections
  kInterpolated,  ///< between the detections around a gap the tracker did not bridge
  kHeld,          ///< nothing found; the last known position is repeated
};
const char* to_string(PointSource s);

/// The object in one frame.
struct TrajectoryPoint {
  int frame = 0;       ///< index into the frames
  double t = 0.0;      ///< seconds since the first frame (frame / fps)
  cv::Point2d center;  ///< centroid of the object's pixels (box centre if tracked)
  cv::Rect2d box;      ///< bounding box
  /// The centre with the camera's motion removed: pixels of the first
  /// frame's view (= center for a still camera and for kBlob).
  cv::Point2d world;
  /// Object size relative to the first frame (kFlow: from the flow; > 1 =
  /// larger, nearer). Relative depth is 1 / scale. kBlob: 1.
  double scale = 1.0;
  /// In-plane rotation since the first frame, degrees, positive = clockwise
  /// on screen (x right, y down). kBlob: 0.
  double angle_deg = 0.0;
  double area = 0.0;        ///< foreground pixels of the object (0 if not detected)
  double confidence = 0.0;  ///< [0,1]: 1 a clean detection, 0.5 tracked, 0.4 interpolated, 0 held
  PointSource source = PointSource::kHeld;
};

/// The manipulated object's path: one point per frame, in frame order.
struct ObjectTrajectory {
  std::vector<TrajectoryPoint> points;  ///< size = number of frames (empty if no object)
  int width = 0, height = 0;            ///< size of the frames, pixels
  double fps = 0.0;
  Tracker tracker = Tracker::kFlow;  ///< which algorithm made it
  /// kFlow: whether the pose (scale, angle) was measured, and the camera's
  /// largest shift from its first view (pixels of the frames).
  bool has_pose = false;
  double camera_shift_px = 0.0;
  /// True when an object that moves was found (points is then non-empty).
  bool found() const { return !points.empty(); }
  /// Fraction of frames with a detection (not tracked, not held).
  double detected_fraction() const;
  /// Straight-line displacement from the first to the last point, pixels.
  cv::Point2d displacement() const;
};

/// Finds the object that moves in `frames` and returns its path, with the
/// algorithm opt.tracker.
/// frames: >= 2 images of one size, CV_8UC3 BGR (CV_8UC1 accepted); fps > 0.
/// Returns an ObjectTrajectory with found() == false when nothing moves
/// (e.g. a still image repeated). Throws episodic::Error for frames of
/// different sizes or types, fewer than 2 frames, or fps <= 0.
ObjectTrajectory extract_object_trajectory(const std::vector<cv::Mat>& frames, double fps,
                                           const TrajectoryOptions& opt = {});

/// The blob method alone (what kBlob runs), same contract.
ObjectTrajectory extract_blob_trajectory(const std::vector<cv::Mat>& frames, double fps,
                                         const TrajectoryOptions& opt = {});

/// The flow method (what kFlow runs; robot/object_motion.cc), same contract.
ObjectTrajectory extract_flow_trajectory(const std::vector<cv::Mat>& frames, double fps,
                                         const TrajectoryOptions& opt = {});

}  // namespace episodic::robot

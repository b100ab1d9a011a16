// episodic/robot/object_match.h — the recalled object, found in the current
// scene by its appearance in the recalled episode.
//
// Usage:
//   // episode_frame: the episode's frame where the object was first seen,
//   // box: the object's box there (ObjectTrajectory point), in its pixels
//   auto m = episodic::robot::match_object(scene, episode_frame, box);
//   if (m) use(m->center, m->box, m->method);   // "features" or "template"
//
// Method:
//  1. local features: SIFT keypoints of the patch (the box grown by 15 %)
//     and of the scene, Lowe's ratio test (0.8), a homography by RANSAC
//     (cv::findHomography, 3 px at the scene's scale); accepted with at
//     least `min_inliers` inliers, a convex projected outline and a size
//     within [1/4, 4] x the expected one. The object's centre is the
//     patch's centre projected by the homography; the in-plane rotation is
//     that of the projected x axis.
//  2. else template matching (cv::matchTemplate, normalised correlation) of
//     the patch, scaled to the scene's resolution, at a few sizes
//     (0.7 .. 1.4); accepted above `min_correlation`. Small and plain
//     objects, which give too few keypoints, are found this way.
//  3. else std::nullopt: the caller falls back to the salient blob
//     (scene_object.h) and says so.
// The patch is taken at the episode's resolution and compared at the
// scene's: episode pixels are scaled by scene size / episode size (x and y
// apart, as the motion plan scales them).
//
// Thread-safety: a pure function of its inputs.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "robot/object_trajectory.h"

namespace episodic::robot {

struct ObjectMatchOptions {
  /// Least RANSAC inliers for a feature match.
  int min_inliers = 8;
  /// Lowe's ratio between the best and second-best descriptor distance.
  double ratio = 0.8;
  /// Least normalised correlation for a template match.
  double min_correlation = 0.5;
  /// The patch is the object's box grown by this fraction on every side.
  double patch_margin = 0.15;
};

struct ObjectMatch {
  cv::Point2d center;    ///< the object's centre in the scene, pixels
  cv::Rect2d box;        ///< its box in the scene, pixels
  std::string method;    ///< "features" or "template"
  double angle_deg = 0;  ///< in-plane rotation from episode to scene (features), clockwise positive
  double scale = 1;      ///< size in the scene / size in the episode, after the resolution scaling
  int inliers = 0;       ///< features: RANSAC inliers
  double score = 0;      ///< features: inlier fraction; template: correlation
};

/// scene, episode_frame: CV_8UC3 BGR (sizes may differ); object_box: the
/// object in episode_frame's pixels; object_center: its centre there (the
/// trajectory's, which may differ from the box's centre). std::nullopt when
/// neither method accepts a match. Throws episodic::Error for empty images or
/// a box that does not overlap the episode frame.
std::optional<ObjectMatch> match_object(const cv::Mat& scene, const cv::Mat& episode_frame,
                                        const cv::Rect2d& object_box, cv::Point2d object_center,
                                        const ObjectMatchOptions& opt = {});

/// Where the recalled object is in the scene, and how it was found.
struct SceneObjectFound {
  cv::Point2d center;  ///< scene pixels
  cv::Rect2d box;      ///< scene pixels
  /// "features", "template" (match_object) or "salient blob" (the fallback,
  /// scene_object.h); empty when nothing was found.
  std::string from;
  std::optional<ObjectMatch> match;  ///< the match, when there was one
  int episode_frame = -1;            ///< frame of the episode the patch came from
  bool found() const { return !from.empty(); }
};

/// The object of `trajectory` (extracted from `episode_frames`, which may be
/// at another resolution than the trajectory's frames: the patch is scaled)
/// looked for in `scene`: its patch from its first detected frame, matched
/// by match_object(); else the scene's salient blob. scene: CV_8UC3 BGR.
SceneObjectFound find_recalled_object(const cv::Mat& scene, const std::vector<cv::Mat>& episode_frames,
                                      const ObjectTrajectory& trajectory, const ObjectMatchOptions& opt = {});

}  // namespace episodic::robot

// episodic/robot/trajectory_frames.h — internal to the robot component: the
// input checks and the downscale shared by both trackers
// (object_trajectory.cc, object_motion.cc), and the flow tracker's turn
// on the object's rim.
#pragma once

#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "robot/object_trajectory.h"

namespace episodic::robot::detail {

/// Throws episodic::Error unless input holds >= 2 frames of one size and
/// type (CV_8UC3 or CV_8UC1) and fps > 0.
void check_input(const std::vector<cv::Mat>& input, double fps);

/// BGR copies with the longer side <= opt.max_side (area downscale);
/// `scale` = their pixels per input pixel.
std::vector<cv::Mat> processing_frames(const std::vector<cv::Mat>& input, const TrajectoryOptions& opt,
                                       double& scale);

/// The turn (degrees, clockwise positive) of an object from grey frame f to
/// grey frame g read on its rim, around its centres cf and cg, over radii
/// 0.45 to 1.05 x `radius`: the shift along the angle that best explains
/// the rim's pixels that changed. nullopt where the change does not go
/// round the rim or no shift within ±30° explains it clearly better than
/// none (object_motion.cc). Samples outside the frame do not count.
std::optional<double> rim_turn_deg(const cv::Mat& f, const cv::Mat& g, cv::Point2d cf, cv::Point2d cg,
                                   double radius);

/// An arm holding an object forms one foreground blob with it: the thick
/// part (what survives an opening by 0.6 x the blob's largest inscribed
/// radius) when it no longer touches the frame's edge. label_mask: the
/// blob's pixels (CV_8U 0/255, frame size); roi: its box. Returns false when
/// nothing thick enough stands apart; else sets the part's centroid, box
/// and pixel count.
bool trim_arm(const cv::Mat& label_mask, const cv::Rect& roi, cv::Size frame, double min_area,
              cv::Point2d& centre, cv::Rect& box, double& area);

}  // namespace episodic::robot::detail

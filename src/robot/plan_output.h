// episodic/robot/plan_output.h — what a robot stack and a person read from a
// motion plan: CSV and JSON trajectories with timestamps, and one picture.
//
// Usage:
//   episodic::write_file_atomic(dir / "trajectory.csv", episodic::robot::trajectory_csv(plan.adapted));
//   nlohmann::json j = episodic::robot::plan_json(plan);
//   cv::Mat png = episodic::robot::render_plan(scene, episode_frame, plan, "#12 pushing cup");
//
// Formats (docs/robot.md):
//  * CSV: a header line `t,x,y,z_rel,angle_deg` (a 2-D path: `t,x,y`), with
//    `,X_m,Y_m,Z_m` when a metric path is given, then one line per sample;
//    t in seconds from the start of the motion, x and y in scene pixels (x
//    right, y down), z_rel the depth relative to the start, angle_deg the
//    in-plane rotation from the start (clockwise on screen positive), X, Y,
//    Z metres in the camera frame (x right, y down, z forward).
//  * JSON: plan_json() gives {"units", "camera", "trajectory": [{"t","x",
//    "y","z_rel","angle_deg"[,"X_m","Y_m","Z_m"]}...], "start", "goal",
//    "displacement", "duration_s", "dt_s", "demonstration": {...},
//    "dmp": {...}}; the `act` command adds the recalled episode and the paths.
#pragma once

#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "robot/motion_plan.h"

namespace episodic::robot {

/// CSV lines for a 2-D (x, y) or 4-D (x, y, z_rel, angle_deg) path, 6
/// decimals; `metric` (3-D, X, Y, Z metres, same length) adds three columns.
/// Throws for a path of another dimension count.
std::string trajectory_csv(const TimedPath& path, const TimedPath* metric = nullptr);
/// [{"t": ..., "x": ..., "y": ..., ...}, ...], the CSV's columns as keys.
nlohmann::json trajectory_json(const TimedPath& path, const TimedPath* metric = nullptr);
/// The plan as JSON (see the header comment).
nlohmann::json plan_json(const MotionPlan& plan);

/// Two panels of equal height `panel_height`, side by side: left the scene
/// with the adapted trajectory (green start, red goal, arrow), right
/// `episode_frame` (a key frame of the recalled episode, e.g. its first and
/// last frames blended to show the object's start and end) with the extracted trajectory (yellow; points that were
/// tracked rather than detected drawn hollow) and the object's boxes at the
/// start and end. Captions are drawn above each panel.
/// scene, episode_frame: CV_8UC3 BGR. Returns CV_8UC3 BGR.
cv::Mat render_plan(const cv::Mat& scene, const cv::Mat& episode_frame, const MotionPlan& plan,
                    const std::string& scene_caption, const std::string& episode_caption,
                    int panel_height = 384);

}  // namespace episodic::robot

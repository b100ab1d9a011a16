// episodic/robot/act.h — `episodic act` as a library call: from a still scene
// to a robot motion through the memory (paper Sec. IV-E).
//
// Usage:
//   episodic::robot::ActRequest req;
//   req.memory = "robot.db";                 // or req.episode = "demo.webm"
//   req.scene_path = "scene.png";            // read unless req.scene is set
//   req.object_box = cv::Rect2d(40, 60, 20, 20);   // optional; else found by appearance
//   episodic::robot::ActResult r = episodic::robot::act(req);
//   r.episode.label, r.plan.adapted (t, x, y in scene pixels), r.picture (BGR)
//   nlohmann::json j = episodic::robot::act_json(r, req);   // what `act --json` prints
//
// Steps: the scene; the episode (the memory's best match for the still
// scene, memory/recall.h, or the given video); every frame of it
// (video/frame_sequence.h); the object's trajectory in it (with `tracker`,
// robot/object_trajectory.h); the object in the scene: the given point or
// box, else the episode's object found by its appearance
// (robot/object_match.h: local features, then template matching), else the
// scene's most salient blob (robot/scene_object.h) — `object_from` says
// which; the motion plan, in metres when `camera.table_distance` is set
// (robot/motion_plan.h); the picture of the plan (robot/plan_output.h). Nothing is written to disk: the
// `act` command writes trajectory.csv, trajectory.json and act.png from the
// result. This file is the one place where robot/ meets the memory (target
// episodic_robot_act); the rest of robot/ is torch-free. It never links the
// training code.
//
// Thread-safety: act() holds no shared state; a call with `memory` opens the
// memory and its model itself, one with `recalled` opens neither.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "robot/motion_plan.h"
#include "robot/object_match.h"

namespace episodic::robot {

/// The episode the motion is learnt from.
struct ActEpisode {
  std::string source;                    ///< video file or frame folder
  std::optional<double> start_s, end_s;  ///< its segment, when it has one
  std::optional<int64_t> id;             ///< memory id (recalled episodes only)
  std::string label, clip_id, robot;
  std::string split, created_at;  ///< as the memory holds them (recalled episodes only)
  std::optional<double> score;    ///< recall similarity
  int frames_read = 0;            ///< frames decoded for tracking
  double fps = 0;
};

struct ActRequest {
  /// Where the episode comes from; exactly one is set:
  /// * `memory`: recalled from it for the scene (with `model`, or the
  ///   memory's own checkpoint when empty);
  /// * `episode`: a video file or frame folder to imitate;
  /// * `recalled`: an episode the caller has recalled already (the service,
  ///   which holds the memory and the model): its source and segment are
  ///   read as they are; nothing is opened or recalled again.
  std::filesystem::path memory, model, episode;
  std::optional<ActEpisode> recalled;
  /// Recall with "none", "K" (plain PCA) or "class-mean:K" (memory/recall.h).
  std::string pca = "none";
  /// The still scene. `scene_path` is what recall reads and what errors and
  /// the JSON name; `scene` (CV_8UC3 BGR), when not empty, is used instead of
  /// decoding `scene_path` again.
  std::filesystem::path scene_path;
  cv::Mat scene;
  /// The object to move, in scene pixels: a point, or a box (its centre);
  /// neither = the episode's object found in the scene (see above).
  std::optional<cv::Point2d> object;
  std::optional<cv::Rect2d> object_box;
  /// Sample spacing and duration of the motion, s (0 = as demonstrated).
  double dt = 0, duration = 0;
  /// DMP basis functions per dimension.
  int basis = 40;
  /// The tracker that follows the episode's object (`--tracker`).
  Tracker tracker = Tracker::kFlow;
  /// Intrinsics and table distance for a plan in metres (`--fx --fy --cx
  /// --cy --table-distance`).
  CameraModel camera;
  /// Progress bars on stderr while decoding and tracking.
  bool progress = false;
};

struct ActResult {
  ActEpisode episode;
  /// The object in the scene (pixels), how it was found ("given", "given
  /// box", "features", "template", "salient blob") and its box when known.
  cv::Point2d object;
  std::string object_from;
  std::optional<cv::Rect2d> object_box;
  /// The appearance match, when the object was found by it, and the
  /// episode frame its patch came from.
  std::optional<ObjectMatch> match;
  int match_episode_frame = -1;
  cv::Size scene_size;
  /// The plan; plan.adapted holds the trajectory points (t [T], (x, y) [T, 2]).
  MotionPlan plan;
  /// Scene with the adapted motion beside the episode with its extracted
  /// trajectory (plan_output.h render_plan), CV_8UC3 BGR.
  cv::Mat picture;
};

/// Runs the pipeline. Throws episodic::Error naming the file and the problem:
/// unreadable scene, object outside the scene, an object neither found by
/// appearance nor standing out, an empty
/// memory, a recalled episode whose source video is gone, an episode that
/// shows no moving object.
ActResult act(const ActRequest& request);

/// The JSON document of `act --json` and trajectory.json, without its
/// "files" member: plan_json() plus "episode" (memory/episode_json.h's
/// fields, with score, frames_read and fps), "scene" and (when recalled from
/// `memory`) "recall" (docs/robot.md).
nlohmann::json act_json(const ActResult& result, const ActRequest& request);

/// `picture` encoded as PNG bytes (for a caller that sends it rather than
/// writing it). Throws episodic::Error when encoding fails.
std::vector<uint8_t> png_bytes(const cv::Mat& picture);

}  // namespace episodic::robot

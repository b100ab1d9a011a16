// episodic/robot/act_eval.h — `episodic eval act`: how well the robot
// pipeline finds and follows the manipulated object, on a synthetic dataset
// whose generator recorded every object's path.
//
// Usage:
//   episodic::robot::ActEvalOptions o;
//   o.data = "data/synth-real";          // written by `episodic dataset synth`
//   o.tracker = episodic::robot::Tracker::kBlob;
//   episodic::robot::ActEvalSummary s = episodic::robot::evaluate_act(o);
//   std::cout << episodic::robot::act_eval_table({s});
//
// Per clip of the split (validation by default): every frame is decoded at
// the source resolution, the object's trajectory extracted
// (object_trajectory.h, with `tracker`), and the scene is the clip's first
// frame: the recalled object is looked for in it (object_match.h
// find_recalled_object: by appearance, salient blob as the fallback). The
// clip is scored against the generator's truth (episodic-synth.json,
// `objects[object][frame] = [cx, cy, x0, y0, x1, y1, radius, angle_deg]`);
// for the classes with two moving objects, against the one the trajectory
// follows more closely.
//
// Measures (all in pixels of the source video):
//  * found: the scene object within `found_px` of the truth in frame 0, % of clips;
//  * trajectory error: |centre - truth| per frame, mean and 90th percentile
//    over every frame of every clip where an object was found (a clip without
//    one counts each frame as the frame's diagonal);
//  * tracked: share of frames with a position that is not held (detected,
//    tracked or interpolated), % of all frames;
//  * rotation (Turning ... clockwise / counterclockwise): |estimated −
//    true| change of the in-plane angle from the first to the last frame,
//    degrees: mean, and % within 20°;
//  * depth (Moving ... closer / away): % of clips whose relative depth
//    changes with the sign of the truth (nearer = the radius grows), and
//    how far the measured change of size is off: exp(median over those
//    clips of |ln(estimated / true scale change)|), a factor ≥ 1 (1 = right;
//    2 = twice or half the true change).
// With `sheets`, every clip also gets a picture to look at where it goes
// wrong: `<sheets>/<tracker>-<id>.png`, every 4th frame at twice its size
// with the truth's box and centre (green), the trajectory's (red; a hollow
// dot where it is not detected) and, in frame 0, the scene object (cyan
// cross), over a title with the clip's class and errors.
// Thread-safety: evaluate_act() uses `threads` worker threads of its own.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "robot/object_trajectory.h"

namespace episodic::robot {

struct ActEvalOptions {
  /// Dataset folder written by `episodic dataset synth` (with episodic-synth.json).
  std::filesystem::path data;
  /// "validation" or "train".
  std::string split = "validation";
  Tracker tracker = Tracker::kFlow;
  /// At most this many clips (the first ones, classes interleaved); 0 = all.
  int limit = 0;
  /// The scene object counts as found within this distance of the truth, pixels.
  double found_px = 10.0;
  /// Worker threads (clips in parallel); 0 = number of cores.
  int threads = 0;
  /// Folder for one contact sheet per clip (PNG, see above); empty = none.
  std::filesystem::path sheets;
  bool progress = false;
};

/// One clip's scores.
struct ActEvalClip {
  std::string id;
  int class_index = 0;
  int frames = 0;
  bool object_found = false;  ///< the trajectory found a moving object
  std::string scene_from;     ///< how the scene object was found (find_recalled_object)
  double scene_error_px = 0;  ///< scene object to the truth in frame 0
  double mean_error_px = 0;   ///< trajectory, mean over frames
  double tracked_fraction = 0;
  /// Turning classes: estimated and true angle change, degrees (NaN otherwise).
  double angle_est_deg, angle_true_deg;
  /// Closer / away classes: estimated and true scale change (last / first; NaN otherwise).
  double scale_est, scale_true;
};

struct ActEvalSummary {
  Tracker tracker = Tracker::kFlow;
  std::string data, split;
  int width = 0, height = 0;  ///< source resolution of the clips
  int clips = 0;
  double found_pct = 0;  ///< scene object within found_px
  double mean_px = 0, p90_px = 0;
  double tracked_pct = 0;
  int turning_clips = 0;
  double angle_error_deg = 0;   ///< mean over the turning clips
  double angle_within_pct = 0;  ///< % of turning clips within 20 degrees
  int depth_clips = 0;
  double depth_sign_pct = 0;  ///< % of closer/away clips with the right sign
  double scale_off = 0;       ///< median factor the measured size change is off by (≥ 1)
  std::vector<ActEvalClip> per_clip;
};

/// Runs the evaluation. Throws episodic::Error naming the file when the
/// folder has no episodic-synth.json, it is corrupt, it lacks the radius and
/// angle of the truth (a dataset written before they were recorded), or a
/// clip's video is missing or does not decode.
ActEvalSummary evaluate_act(const ActEvalOptions& opt);

/// A Markdown table, one row per summary (e.g. flow beside blob).
std::string act_eval_table(const std::vector<ActEvalSummary>& rows);
/// The summary and every clip's scores.
nlohmann::json act_eval_json(const ActEvalSummary& s);

}  // namespace episodic::robot

#include "robot/act.h"

#include <cstdio>

#include <opencv2/imgcodecs.hpp>

#include "memory/episode_json.h"
#include "memory/recall.h"
#include "video/frame_sequence.h"
#include "robot/plan_output.h"
#include "robot/object_match.h"
#include "robot/scene_object.h"
#include "util/error.h"
#include "util/strings.h"

namespace episodic::robot {
namespace {
namespace fs = std::filesystem;


// The object given by the caller (point or box); false when none was given.
bool given_object(const ActRequest& req, ActResult& r) {
  if (req.object) {
    r.object = *req.object;
    r.object_from = "given";
  } else if (req.object_box) {
    const cv::Rect2d& b = *req.object_box;
    if (b.width <= 0 || b.height <= 0) throw Error("object box: width and height must be > 0");
    r.object_box = b;
    r.object = {b.x + b.width / 2, b.y + b.height / 2};
    r.object_from = "given box";
  } else {
    return false;
  }
  return true;
}

void check_inside(const ActRequest& req, const cv::Mat& scene, const ActResult& r) {
  if (r.object.x < 0 || r.object.y < 0 || r.object.x >= scene.cols || r.object.y >= scene.rows)
    throw Error("the object position (" + fixed(r.object.x, 1) + ", " + fixed(r.object.y, 1) +
                ") lies outside the scene '" + req.scene_path.string() + "' (" + std::to_string(scene.cols) +
                "x" + std::to_string(scene.rows) + ")");
}

// The memory's best match for the still scene.
ActEpisode recall_episode(const ActRequest& req) {
  Recaller recaller = Recaller::open(req.memory,
                                     req.model.empty() ? std::nullopt : std::optional<fs::path>(req.model));
  RecallOptions opt;
  opt.top = 1;
  opt.pca = req.pca;
  opt.key_frames = false;
  const std::vector<Match> m = recaller.recall_still(req.scene_path, opt);
  if (m.empty())
    throw Error("memory '" + redact_locator(req.memory.string()) + "' holds no episode to recall");
  ActEpisode ep;
  ep.source = m[0].source;
  ep.start_s = m[0].start_s;
  ep.end_s = m[0].end_s;
  ep.id = m[0].id;
  ep.label = m[0].label;
  ep.clip_id = m[0].clip_id;
  ep.robot = m[0].robot;
  ep.split = m[0].split;
  ep.created_at = m[0].created_at;
  ep.score = m[0].score;
  std::error_code ec;
  if (!fs::exists(ep.source, ec))
    throw Error("recalled episode " + std::to_string(m[0].id) + " of memory '" +
                redact_locator(req.memory.string()) + "': its source '" + ep.source +
                "' no longer exists; the trajectory is extracted from the source video");
  return ep;
}

template <class T>
nlohmann::json optional_json(const std::optional<T>& v) {
  return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
}

}  // namespace

ActResult act(const ActRequest& req) {
  const int sources = !req.memory.empty() + !req.episode.empty() + req.recalled.has_value();
  if (sources != 1)
    throw Error("act: give either a memory to recall the episode from or an episode video, not " +
                std::string(sources == 0 ? "neither" : "both"));
  const cv::Mat scene = req.scene.empty() ? cv::imread(req.scene_path.string(), cv::IMREAD_COLOR) : req.scene;
  if (scene.empty())
    throw Error("cannot read scene image '" + req.scene_path.string() + "': not a decodable image");

  ActResult r;
  r.scene_size = scene.size();
  const bool given = given_object(req, r);
  if (given) check_inside(req, scene, r);

  if (req.recalled) r.episode = *req.recalled;
  else if (!req.episode.empty()) r.episode.source = req.episode.string();
  else r.episode = recall_episode(req);

  ReadFramesOptions ro;
  ro.start_s = r.episode.start_s;
  ro.end_s = r.episode.end_s;
  ro.progress = req.progress;
  const FrameSequence seq = read_all_frames(r.episode.source, ro);
  r.episode.frames_read = static_cast<int>(seq.frames.size());
  r.episode.fps = seq.fps;

  PlanOptions po;
  po.dt = req.dt;
  po.duration = req.duration;
  po.dmp.basis_functions = req.basis;
  po.trajectory.progress = req.progress;
  po.trajectory.tracker = req.tracker;
  po.camera = req.camera;
  const ObjectTrajectory extracted = extract_object_trajectory(seq.frames, seq.fps, po.trajectory);
  if (!extracted.found())
    throw Error("the episode '" + r.episode.source + "' shows no moving object (" +
                std::to_string(seq.frames.size()) + " frames): no trajectory to learn from");
  if (!given) {
    // The recalled object, found in the scene by its appearance in the episode.
    const SceneObjectFound found = find_recalled_object(scene, seq.frames, extracted);
    if (!found.found())
      throw Error(
          "the episode's object is not found in the scene '" + req.scene_path.string() +
          "' and nothing stands out in it; give its position with --object x,y or --object-box x,y,w,h");
    r.object = found.center;
    r.object_box = found.box;
    r.object_from = found.from;
    r.match = found.match;
    r.match_episode_frame = found.episode_frame;
    check_inside(req, scene, r);
  }
  r.plan = plan_motion(extracted, scene.size(), r.object, po);

  std::string caption = r.episode.id ? "recalled episode #" + std::to_string(*r.episode.id) : "episode";
  if (!r.episode.label.empty()) caption += " '" + r.episode.label + "'";
  caption += ": extracted trajectory";
  // The first and last frames blended: the object at its start and its end.
  cv::Mat key;
  cv::addWeighted(seq.frames.front(), 0.5, seq.frames.back(), 0.5, 0.0, key);
  r.picture = render_plan(scene, key, r.plan, "scene: adapted trajectory", caption);
  return r;
}

nlohmann::json act_json(const ActResult& r, const ActRequest& req) {
  nlohmann::json j = plan_json(r.plan);
  const ActEpisode& ep = r.episode;
  Episode e;
  e.source = ep.source;
  e.start_s = ep.start_s;
  e.end_s = ep.end_s;
  e.label = ep.label;
  e.clip_id = ep.clip_id;
  e.robot = ep.robot;
  e.split = ep.split;
  e.created_at = ep.created_at;
  nlohmann::json je = episode_json(e);
  je["id"] = optional_json(ep.id);
  je["score"] = optional_json(ep.score);
  je["frames_read"] = ep.frames_read;
  je["fps"] = ep.fps;
  j["episode"] = je;
  if (!req.memory.empty())
    j["recall"] = {
        {"memory", redact_locator(req.memory.string())}, {"model", req.model.string()}, {"pca", req.pca}};
  nlohmann::json js;
  js["image"] = fs::absolute(req.scene_path).string();
  js["width"] = r.scene_size.width;
  js["height"] = r.scene_size.height;
  js["object"] = {{"x", r.object.x}, {"y", r.object.y}, {"from", r.object_from}};
  if (r.match)
    js["object"]["match"] = {{"method", r.match->method},       {"episode_frame", r.match_episode_frame},
                             {"inliers", r.match->inliers},     {"score", r.match->score},
                             {"angle_deg", r.match->angle_deg}, {"scale", r.match->scale}};
  if (r.object_box)
    js["object"]["box"] = {r.object_box->x, r.object_box->y, r.object_box->width, r.object_box->height};
  j["scene"] = js;
  return j;
}

std::vector<uint8_t> png_bytes(const cv::Mat& picture) {
  std::vector<uint8_t> out;
  if (picture.empty() || !cv::imencode(".png", picture, out)) throw Error("cannot encode the picture as PNG");
  return out;
}

}  // namespace episodic::robot

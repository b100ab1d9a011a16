// `episodic act` — from a recalled episode to a robot motion (paper Sec. IV-E):
// recall the episode that best matches a still scene, extract the moving
// object's trajectory from the episode's video, learn a DMP and replay it
// from the object in the scene. docs/robot.md.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "apps/episodic/commands.h"
#include "robot/frame_sequence.h"
#include "robot/motion_plan.h"
#include "robot/plan_output.h"
#include "robot/scene_object.h"
#include "util/error.h"
#include "util/file_util.h"
#include "memory/recall.h"

namespace episodic::cli {
namespace {
namespace fs = std::filesystem;

struct ActArgs {
  std::string model, memory, pca = "none";
  std::string episode;
  std::string scene;
  std::string object, object_box;
  std::string out = "act";
  bool json = false;
  double dt = 0, duration = 0;
  int basis = 40;
};

/// The episode the motion is learnt from.
struct EpisodeRef {
  std::string source;
  std::optional<double> start_s, end_s;
  std::optional<int64_t> id;
  std::string label, clip_id;
  std::optional<double> score;
};

std::vector<double> parse_numbers(const std::string& text, size_t want, const std::string& flag) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    size_t used = 0;
    double x = 0;
    try {
      x = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != item.size() || !std::isfinite(x))
      throw Error(flag + " '" + text + "': '" + item + "' is not a number");
    v.push_back(x);
  }
  if (v.size() != want)
    throw Error(flag + " '" + text + "': expected " + std::to_string(want) +
                " comma-separated numbers, got " + std::to_string(v.size()));
  return v;
}

std::string fmt(double v, int decimals = 1) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", decimals, v);
  return b;
}

void run_act(const ActArgs& a) {
  // Scene and the object in it.
  const cv::Mat scene = cv::imread(a.scene, cv::IMREAD_COLOR);
  if (scene.empty()) throw Error("cannot read scene image '" + a.scene + "': not a decodable image");
  cv::Point2d object;
  std::string object_from;
  std::optional<cv::Rect2d> object_box;
  if (!a.object.empty()) {
    const auto v = parse_numbers(a.object, 2, "--object");
    object = {v[0], v[1]};
    object_from = "given";
  } else if (!a.object_box.empty()) {
    const auto v = parse_numbers(a.object_box, 4, "--object-box");
    if (v[2] <= 0 || v[3] <= 0)
      throw Error("--object-box '" + a.object_box + "': width and height must be > 0");
    object_box = cv::Rect2d(v[0], v[1], v[2], v[3]);
    object = {v[0] + v[2] / 2, v[1] + v[3] / 2};
    object_from = "given box";
  } else {
    const auto found = robot::find_salient_object(scene);
    if (!found)
      throw Error("no object stands out in the scene '" + a.scene +
                  "'; give its position with --object x,y or --object-box x,y,w,h");
    object = found->center;
    object_box = found->box;
    object_from = "salient blob";
  }
  if (object.x < 0 || object.y < 0 || object.x >= scene.cols || object.y >= scene.rows)
    throw Error("the object position (" + fmt(object.x) + ", " + fmt(object.y) +
                ") lies outside the scene '" + a.scene + "' (" + std::to_string(scene.cols) + "x" +
                std::to_string(scene.rows) + ")");

  // The episode: the memory's best match for the still scene, or the given video.
  EpisodeRef ep;
  if (!a.episode.empty()) {
    ep.source = a.episode;
  } else {
    Recaller r = Recaller::open(a.memory, a.model.empty()
                                              ? std::nullopt
                                              : std::optional<fs::path>(a.model));
    RecallOptions opt;
    opt.top = 1;
    opt.pca = a.pca;
    opt.key_frames = false;
    const std::vector<Match> m = r.recall_still(a.scene, opt);
    if (m.empty()) throw Error("memory '" + redact_locator(a.memory) + "' holds no episode to recall");
    ep.source = m[0].source;
    ep.start_s = m[0].start_s;
    ep.end_s = m[0].end_s;
    ep.id = m[0].id;
    ep.label = m[0].label;
    ep.clip_id = m[0].clip_id;
    ep.score = m[0].score;
    std::error_code ec;
    if (!fs::exists(ep.source, ec))
      throw Error("recalled episode " + std::to_string(m[0].id) + " of memory '" + redact_locator(a.memory) +
                  "': its source '" + ep.source +
                  "' no longer exists; the trajectory is extracted from the source video");
  }

  robot::ReadFramesOptions ro;
  ro.start_s = ep.start_s;
  ro.end_s = ep.end_s;
  ro.progress = true;
  const robot::FrameSequence seq = robot::read_all_frames(ep.source, ro);

  robot::PlanOptions po;
  po.dt = a.dt;
  po.duration = a.duration;
  po.dmp.basis_functions = a.basis;
  po.trajectory.progress = true;
  const robot::MotionPlan plan = robot::plan_motion(seq, scene.size(), object, po);

  // Outputs.
  const fs::path out = a.out;
  const fs::path csv = out / "trajectory.csv", json_path = out / "trajectory.json",
                 png = out / "act.png";
  write_file_atomic(csv, robot::trajectory_csv(plan.adapted));

  std::string ep_caption = ep.id ? "recalled episode #" + std::to_string(*ep.id) : "episode";
  if (!ep.label.empty()) ep_caption += " '" + ep.label + "'";
  ep_caption += ": extracted trajectory";
  // The first and last frames blended: the object at its start and its end.
  cv::Mat key;
  cv::addWeighted(seq.frames.front(), 0.5, seq.frames.back(), 0.5, 0.0, key);
  const cv::Mat picture = robot::render_plan(scene, key, plan,
                                             "scene: adapted trajectory", ep_caption);
  write_atomic_with(png, [&](const fs::path& tmp) {
    if (!cv::imwrite(tmp.string(), picture)) throw Error("cannot write '" + tmp.string() + "'");
  });

  nlohmann::json j = robot::plan_json(plan);
  nlohmann::json je;
  je["source"] = ep.source;
  je["start_s"] = ep.start_s ? nlohmann::json(*ep.start_s) : nlohmann::json(nullptr);
  je["end_s"] = ep.end_s ? nlohmann::json(*ep.end_s) : nlohmann::json(nullptr);
  je["id"] = ep.id ? nlohmann::json(*ep.id) : nlohmann::json(nullptr);
  je["label"] = ep.label;
  je["clip_id"] = ep.clip_id;
  je["score"] = ep.score ? nlohmann::json(*ep.score) : nlohmann::json(nullptr);
  je["frames_read"] = seq.frames.size();
  je["fps"] = seq.fps;
  j["episode"] = je;
  if (!a.memory.empty())
    j["recall"] = {{"memory", redact_locator(a.memory)}, {"model", a.model}, {"pca", a.pca}};
  nlohmann::json js;
  js["image"] = fs::absolute(a.scene).string();
  js["width"] = scene.cols;
  js["height"] = scene.rows;
  js["object"] = {{"x", object.x}, {"y", object.y}, {"from", object_from}};
  if (object_box)
    js["object"]["box"] = {object_box->x, object_box->y, object_box->width, object_box->height};
  j["scene"] = js;
  j["files"] = {{"csv", csv.string()}, {"json", json_path.string()}, {"picture", png.string()}};
  write_file_atomic(json_path, j.dump(2) + "\n");

  if (a.json) {
    std::printf("%s\n", j.dump(2).c_str());
    return;
  }
  std::string who = ep.id ? "recalled episode #" + std::to_string(*ep.id) : "episode";
  if (!ep.label.empty()) who += " '" + ep.label + "'";
  if (ep.score) who += " (score " + fmt(*ep.score, 4) + ")";
  std::printf("%s: %s\n", who.c_str(), ep.source.c_str());
  std::printf("object in the scene: (%s, %s) px, %s\n", fmt(object.x).c_str(), fmt(object.y).c_str(),
              object_from.c_str());
  std::printf("extracted trajectory: %zu frames at %s fps, %s %% detected, displacement (%+.1f, %+.1f) px\n",
              plan.extracted.points.size(), fmt(seq.fps, 2).c_str(),
              fmt(100 * plan.extracted.detected_fraction(), 0).c_str(), plan.episode_displacement.x,
              plan.episode_displacement.y);
  std::printf("adapted motion: %d samples over %s s from (%s, %s) to (%s, %s) px\n", plan.adapted.size(),
              fmt(plan.adapted.t.back(), 3).c_str(), fmt(plan.scene_start.x).c_str(),
              fmt(plan.scene_start.y).c_str(), fmt(plan.scene_goal.x).c_str(),
              fmt(plan.scene_goal.y).c_str());
  std::printf("wrote %s\n      %s\n      %s\n", csv.c_str(), json_path.c_str(), png.c_str());
}

}  // namespace

void add_robot_commands(CLI::App& app) {
  auto args = std::make_shared<ActArgs>();
  auto* act = app.add_subcommand(
      "act",
      "Recall the episode that best matches a still scene and turn it into a robot motion for "
      "the object in the scene: extract the moving object's trajectory from the episode's "
      "video, learn a DMP, replay it from the object (CSV + JSON trajectory, PNG picture)");
  auto* memory = act->add_option("--memory", args->memory, "Memory to recall the episode from: SQLite file or postgresql:// connection string");
  act->add_option("--model", args->model,
                  "Model checkpoint (default: the one the memory was built with)")
      ->needs(memory);
  act->add_option("--pca", args->pca, "Recall with none, K (plain PCA) or class-mean:K")
      ->needs(memory);
  act->add_option("--episode", args->episode,
                  "Instead of recalling: the video file or frame folder of the episode to imitate")
      ->check(CLI::ExistingPath)
      ->excludes(memory);
  act->add_option("--scene", args->scene, "Still image of the current scene")
      ->required()
      ->check(CLI::ExistingFile);
  auto* obj = act->add_option("--object", args->object,
                              "Object position in the scene, x,y pixels (default: the most salient blob)");
  act->add_option("--object-box", args->object_box, "Object box in the scene, x,y,w,h pixels")
      ->excludes(obj);
  act->add_option("--out", args->out, "Output folder (trajectory.csv, trajectory.json, act.png)");
  act->add_flag("--json", args->json, "Print the result as JSON");
  act->add_option("--dt", args->dt, "Sample spacing of the motion, s (0 = the episode's frame interval)")
      ->check(CLI::NonNegativeNumber);
  act->add_option("--duration", args->duration, "Duration of the motion, s (0 = as demonstrated)")
      ->check(CLI::NonNegativeNumber);
  act->add_option("--basis", args->basis, "DMP basis functions per dimension")
      ->check(CLI::Range(2, 1000));
  act->callback([args] {
    if (args->memory.empty() && args->episode.empty())
      throw Error("give --memory DB (with --model CKPT) to recall the episode, or --episode VIDEO");
    run_act(*args);
  });
}

}  // namespace episodic::cli

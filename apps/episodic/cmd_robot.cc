// `episodic act` — from a recalled episode to a robot motion (paper Sec. IV-E):
// parses the flags, runs robot::act (robot/act.h) and writes its result
// (trajectory.csv, trajectory.json, act.png). docs/robot.md.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "apps/episodic/commands.h"
#include "robot/act.h"
#include "robot/act_eval.h"
#include "robot/plan_output.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/strings.h"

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
  std::string tracker = "flow";
  std::optional<double> fx, fy, cx, cy, table_distance;
};

struct ActEvalArgs {
  std::string data, split = "validation", report, sheets;
  std::string tracker = "flow,blob";
  int limit = 0, threads = 0;
  double found_px = 10;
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


void run_act(const ActArgs& a) {
  robot::ActRequest req;
  req.scene_path = a.scene;
  req.scene = cv::imread(a.scene, cv::IMREAD_COLOR);
  if (req.scene.empty()) throw Error("cannot read scene image '" + a.scene + "': not a decodable image");
  if (!a.object.empty()) {
    const auto v = parse_numbers(a.object, 2, "--object");
    req.object = cv::Point2d(v[0], v[1]);
  } else if (!a.object_box.empty()) {
    const auto v = parse_numbers(a.object_box, 4, "--object-box");
    if (v[2] <= 0 || v[3] <= 0)
      throw Error("--object-box '" + a.object_box + "': width and height must be > 0");
    req.object_box = cv::Rect2d(v[0], v[1], v[2], v[3]);
  }
  req.memory = a.memory;
  req.model = a.model;
  req.pca = a.pca;
  req.episode = a.episode;
  req.dt = a.dt;
  req.duration = a.duration;
  req.basis = a.basis;
  req.tracker = robot::parse_tracker(a.tracker);
  req.camera.fx = a.fx;
  req.camera.fy = a.fy;
  req.camera.cx = a.cx;
  req.camera.cy = a.cy;
  req.camera.table_distance = a.table_distance;
  req.progress = true;
  const robot::ActResult r = robot::act(req);
  const robot::ActEpisode& ep = r.episode;
  const robot::MotionPlan& plan = r.plan;

  // Outputs.
  const fs::path out = a.out;
  const fs::path csv = out / "trajectory.csv", json_path = out / "trajectory.json", png = out / "act.png";
  write_file_atomic(csv, robot::trajectory_csv(plan.adapted, plan.metric.dims == 3 ? &plan.metric : nullptr));
  write_atomic_with(png, [&](const fs::path& tmp) {
    if (!cv::imwrite(tmp.string(), r.picture)) throw Error("cannot write '" + tmp.string() + "'");
  });
  nlohmann::json j = robot::act_json(r, req);
  j["files"] = {{"csv", csv.string()}, {"json", json_path.string()}, {"picture", png.string()}};
  write_file_atomic(json_path, j.dump(2) + "\n");

  if (a.json) {
    std::printf("%s\n", j.dump(2).c_str());
    return;
  }
  std::string who = ep.id ? "recalled episode #" + std::to_string(*ep.id) : "episode";
  if (!ep.label.empty()) who += " '" + ep.label + "'";
  if (ep.score) who += " (score " + fixed(*ep.score, 4) + ")";
  std::printf("%s: %s\n", who.c_str(), ep.source.c_str());
  std::printf("object in the scene: (%s, %s) px, %s\n", fixed(r.object.x, 1).c_str(),
              fixed(r.object.y, 1).c_str(), r.object_from.c_str());
  std::printf("extracted trajectory: %zu frames at %s fps, %s %% detected, displacement (%+.1f, %+.1f) px\n",
              plan.extracted.points.size(), fixed(ep.fps, 2).c_str(),
              fixed(100 * plan.extracted.detected_fraction(), 0).c_str(), plan.episode_displacement.x,
              plan.episode_displacement.y);
  std::printf(
      "adapted motion: %d samples over %s s from (%s, %s) to (%s, %s) px, depth x%s, turn %+.0f deg\n",
      plan.adapted.size(), fixed(plan.adapted.t.back(), 3).c_str(), fixed(plan.scene_start.x, 1).c_str(),
      fixed(plan.scene_start.y, 1).c_str(), fixed(plan.scene_goal.x, 1).c_str(),
      fixed(plan.scene_goal.y, 1).c_str(), fixed(plan.depth_ratio, 2).c_str(), plan.angle_change_deg);
  if (plan.metric.dims == 3) {
    const int last = plan.metric.size() - 1;
    std::printf("in metres (camera frame): from (%.3f, %.3f, %.3f) to (%.3f, %.3f, %.3f)\n",
                plan.metric.at(0, 0), plan.metric.at(0, 1), plan.metric.at(0, 2), plan.metric.at(last, 0),
                plan.metric.at(last, 1), plan.metric.at(last, 2));
  }
  std::printf("wrote %s\n      %s\n      %s\n", csv.c_str(), json_path.c_str(), png.c_str());
}

void run_act_eval(const ActEvalArgs& a) {
  std::vector<robot::ActEvalSummary> rows;
  std::stringstream list(a.tracker);
  std::string name;
  while (std::getline(list, name, ',')) {
    robot::ActEvalOptions o;
    o.data = a.data;
    o.split = a.split;
    o.tracker = robot::parse_tracker(name);
    o.limit = a.limit;
    o.threads = a.threads;
    o.found_px = a.found_px;
    o.sheets = a.sheets;
    o.progress = true;
    rows.push_back(robot::evaluate_act(o));
  }
  const std::string table = robot::act_eval_table(rows);
  std::printf("%s", table.c_str());
  if (!a.report.empty()) {
    const fs::path dir = a.report;
    fs::create_directories(dir);
    nlohmann::json j = nlohmann::json::array();
    for (const auto& r : rows) j.push_back(robot::act_eval_json(r));
    write_file_atomic(dir / "act_eval.json", j.dump(1) + "\n");
    write_file_atomic(dir / "act_eval.md", table);
    std::printf("wrote %s\n      %s\n", (dir / "act_eval.md").c_str(), (dir / "act_eval.json").c_str());
  }
}

void add_act_eval_command(CLI::App& app) {
  CLI::App* ev = nullptr;
  try {
    ev = app.get_subcommand("eval");
  } catch (const CLI::OptionNotFound&) {
    ev = app.add_subcommand("eval", "Evaluate");
  }
  auto a = std::make_shared<ActEvalArgs>();
  auto* c = ev->add_subcommand(
      "act",
      "How well act finds and follows the manipulated object, on a synthetic dataset with its ground truth "
      "(episodic dataset synth): scene object within 10 px, trajectory error, frames tracked, rotation and "
      "depth; one row per tracker");
  c->add_option("--data", a->data, "Dataset folder written by `episodic dataset synth`")
      ->required()
      ->check(CLI::ExistingDirectory);
  c->add_option("--split", a->split, "validation or train")->check(CLI::IsMember({"validation", "train"}));
  c->add_option("--tracker", a->tracker, "Comma list of trackers to evaluate: flow, blob");
  c->add_option("--limit", a->limit, "At most this many clips (0 = all)")->check(CLI::NonNegativeNumber);
  c->add_option("--threads", a->threads, "Clips in parallel (0 = number of cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--found-px", a->found_px, "The scene object counts as found within this distance, pixels")
      ->check(CLI::PositiveNumber);
  c->add_option("--report", a->report, "Folder for act_eval.md and act_eval.json (per clip)");
  c->add_option("--sheets", a->sheets,
                "Folder for a picture per clip: every 4th frame with the truth (green), the trajectory (red) "
                "and the scene object (cyan), named TRACKER-ID.png");
  c->callback([a] { run_act_eval(*a); });
}

}  // namespace

void add_robot_commands(CLI::App& app) {
  add_act_eval_command(app);
  auto args = std::make_shared<ActArgs>();
  auto* act = app.add_subcommand(
      "act",
      "Recall the episode that best matches a still scene and turn it into a robot motion for "
      "the object in the scene: follow the moving object in the episode's video (position, depth, "
      "rotation), find it in the scene by its appearance, learn a DMP, replay it from the object "
      "(CSV + JSON trajectory, PNG picture)");
  auto* memory = act->add_option(
      "--memory", args->memory,
      "Memory to recall the episode from: SQLite file or postgresql:// connection string");
  act->add_option("--model", args->model, "Model checkpoint (default: the one the memory was built with)")
      ->needs(memory);
  act->add_option("--pca", args->pca, "Recall with none, K (plain PCA) or class-mean:K")->needs(memory);
  act->add_option("--episode", args->episode,
                  "Instead of recalling: the video file or frame folder of the episode to imitate")
      ->check(CLI::ExistingPath)
      ->excludes(memory);
  act->add_option("--scene", args->scene, "Still image of the current scene")
      ->required()
      ->check(CLI::ExistingFile);
  auto* obj = act->add_option("--object", args->object,
                              "Object position in the scene, x,y pixels (default: the episode's object found "
                              "by its appearance, else the most salient blob)");
  act->add_option("--object-box", args->object_box, "Object box in the scene, x,y,w,h pixels")->excludes(obj);
  act->add_option("--out", args->out, "Output folder (trajectory.csv, trajectory.json, act.png)");
  act->add_flag("--json", args->json, "Print the result as JSON");
  act->add_option("--dt", args->dt, "Sample spacing of the motion, s (0 = the episode's frame interval)")
      ->check(CLI::NonNegativeNumber);
  act->add_option("--duration", args->duration, "Duration of the motion, s (0 = as demonstrated)")
      ->check(CLI::NonNegativeNumber);
  act->add_option("--basis", args->basis, "DMP basis functions per dimension")->check(CLI::Range(2, 1000));
  act->add_option("--tracker", args->tracker,
                  "How the episode's object is followed: flow (camera motion removed, rotation and depth "
                  "measured) or blob (static camera, position only)")
      ->check(CLI::IsMember({"flow", "blob"}));
  act->add_option("--fx", args->fx, "Scene camera focal length in x, pixels (default: the scene width)")
      ->check(CLI::PositiveNumber);
  act->add_option("--fy", args->fy, "Focal length in y, pixels (default: fx)")->check(CLI::PositiveNumber);
  act->add_option("--cx", args->cx, "Principal point x, pixels (default: the scene centre)");
  act->add_option("--cy", args->cy, "Principal point y, pixels (default: the scene centre)");
  act->add_option("--table-distance", args->table_distance,
                  "Distance from the camera to the object, metres: the plan is also given in metres")
      ->check(CLI::PositiveNumber);
  act->callback([args] {
    if (args->memory.empty() && args->episode.empty())
      throw Error("give --memory DB (with --model CKPT) to recall the episode, or --episode VIDEO");
    run_act(*args);
  });
}

}  // namespace episodic::cli

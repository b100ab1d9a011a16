// `episodic act` — from a recalled episode to a robot motion (paper Sec. IV-E):
// parses the flags, runs robot::act (robot/act.h) and writes its result
// (trajectory.csv, trajectory.json, act.png). docs/robot.md.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "apps/episodic/commands.h"
#include "robot/act.h"
#include "robot/plan_output.h"
#include "util/error.h"
#include "util/file_util.h"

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
  req.progress = true;
  const robot::ActResult r = robot::act(req);
  const robot::ActEpisode& ep = r.episode;
  const robot::MotionPlan& plan = r.plan;

  // Outputs.
  const fs::path out = a.out;
  const fs::path csv = out / "trajectory.csv", json_path = out / "trajectory.json", png = out / "act.png";
  write_file_atomic(csv, robot::trajectory_csv(plan.adapted));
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
  if (ep.score) who += " (score " + fmt(*ep.score, 4) + ")";
  std::printf("%s: %s\n", who.c_str(), ep.source.c_str());
  std::printf("object in the scene: (%s, %s) px, %s\n", fmt(r.object.x).c_str(), fmt(r.object.y).c_str(),
              r.object_from.c_str());
  std::printf("extracted trajectory: %zu frames at %s fps, %s %% detected, displacement (%+.1f, %+.1f) px\n",
              plan.extracted.points.size(), fmt(ep.fps, 2).c_str(),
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
                              "Object position in the scene, x,y pixels (default: the most salient blob)");
  act->add_option("--object-box", args->object_box, "Object box in the scene, x,y,w,h pixels")->excludes(obj);
  act->add_option("--out", args->out, "Output folder (trajectory.csv, trajectory.json, act.png)");
  act->add_flag("--json", args->json, "Print the result as JSON");
  act->add_option("--dt", args->dt, "Sample spacing of the motion, s (0 = the episode's frame interval)")
      ->check(CLI::NonNegativeNumber);
  act->add_option("--duration", args->duration, "Duration of the motion, s (0 = as demonstrated)")
      ->check(CLI::NonNegativeNumber);
  act->add_option("--basis", args->basis, "DMP basis functions per dimension")->check(CLI::Range(2, 1000));
  act->callback([args] {
    if (args->memory.empty() && args->episode.empty())
      throw Error("give --memory DB (with --model CKPT) to recall the episode, or --episode VIDEO");
    run_act(*args);
  });
}

}  // namespace episodic::cli

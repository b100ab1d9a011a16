#include "robot/motion_plan.h"

#include <algorithm>
#include <cmath>

#include "util/error.h"

namespace episodic::robot {

MotionPlan plan_motion(const FrameSequence& episode, cv::Size scene_size, cv::Point2d scene_object,
                       const PlanOptions& opt) {
  if (scene_size.width <= 0 || scene_size.height <= 0)
    throw Error("motion plan: empty scene size " + std::to_string(scene_size.width) + "x" +
                std::to_string(scene_size.height));
  return plan_motion(extract_object_trajectory(episode.frames, episode.fps, opt.trajectory), scene_size,
                     scene_object, opt);
}

MotionPlan plan_motion(const ObjectTrajectory& extracted, cv::Size scene_size, cv::Point2d scene_object,
                       const PlanOptions& opt) {
  if (scene_size.width <= 0 || scene_size.height <= 0)
    throw Error("motion plan: empty scene size " + std::to_string(scene_size.width) + "x" +
                std::to_string(scene_size.height));
  MotionPlan plan;
  plan.extracted = extracted;
  if (!plan.extracted.found())
    throw Error("the recalled episode shows no moving object (" +
                std::to_string(plan.extracted.points.size()) + " frames): no trajectory to learn from");

  // Reliable points.
  std::vector<const TrajectoryPoint*> pts;
  for (const auto& p : plan.extracted.points)
    if (p.confidence >= opt.min_confidence) pts.push_back(&p);
  if (pts.size() < 3)
    throw Error("the recalled episode's object trajectory has " + std::to_string(pts.size()) +
                " points with confidence >= " + std::to_string(opt.min_confidence) +
                ", at least 3 are needed to learn a motion");

  // Smoothing.
  const int n = static_cast<int>(pts.size());
  const int half = std::max(0, (opt.smooth_window - 1) / 2);
  std::vector<cv::Point2d> pos(n);
  std::vector<double> z(n), ang(n);
  for (int k = 0; k < n; ++k) {
    const int a = std::max(0, k - half), b = std::min(n - 1, k + half);
    const int r = std::min(k - a, b - k);  // symmetric window keeps the ends in place
    cv::Point2d s(0, 0);
    double sz = 0, sa = 0;
    for (int j = k - r; j <= k + r; ++j) {
      s += pts[j]->world;  // camera motion removed
      sz += 1.0 / std::max(1e-6, pts[j]->scale);
      sa += pts[j]->angle_deg;
    }
    pos[k] = s / (2 * r + 1);
    z[k] = sz / (2 * r + 1);
    ang[k] = sa / (2 * r + 1);
  }

  // Rests at the ends.
  int first = 0, last = n - 1;
  if (opt.trim_rest) {
    double travel = 0;
    for (int k = 1; k < n; ++k) travel += std::hypot(pos[k].x - pos[k - 1].x, pos[k].y - pos[k - 1].y);
    const double thr = opt.rest_fraction * travel;
    while (first + 1 < n && std::hypot(pos[first + 1].x - pos[0].x, pos[first + 1].y - pos[0].y) <= thr)
      ++first;
    while (last - 1 > first &&
           std::hypot(pos[last - 1].x - pos[n - 1].x, pos[last - 1].y - pos[n - 1].y) <= thr)
      --last;
    if (last - first + 1 < 3) {  // the object barely moves: keep everything
      first = 0;
      last = n - 1;
    }
  }

  plan.scale_x = static_cast<double>(scene_size.width) / plan.extracted.width;
  plan.scale_y = static_cast<double>(scene_size.height) / plan.extracted.height;
  plan.demonstration.dims = 4;
  TimedPath scaled;
  scaled.dims = 4;
  const double t0 = pts[first]->t;
  // Depth relative to the demonstration's start, the angle from it.
  const double z0 = z[first], a0 = ang[first];
  for (int k = first; k <= last; ++k) {
    plan.demonstration.push(pts[k]->t - t0, {pos[k].x, pos[k].y, z[k] / z0, ang[k] - a0});
    scaled.push(pts[k]->t - t0, {pos[k].x * plan.scale_x, pos[k].y * plan.scale_y, z[k] / z0, ang[k] - a0});
  }
  plan.depth_ratio = z[n - 1] / z[0];
  plan.angle_change_deg = ang[n - 1] - ang[0];
  plan.first_frame = pts[first]->frame;
  // The whole demonstrated displacement (the trimmed rests included: they
  // hold the exact start and end positions).
  plan.episode_displacement = pos[n - 1] - pos[0];
  plan.scene_displacement = {plan.episode_displacement.x * plan.scale_x,
                             plan.episode_displacement.y * plan.scale_y};

  const Dmp dmp = Dmp::learn(scaled, opt.dmp);
  plan.dmp_duration = dmp.duration();
  plan.dmp_alpha_x = dmp.alpha_x();
  plan.dmp_basis_functions = opt.dmp.basis_functions;
  plan.scene_start = scene_object;
  plan.scene_goal = scene_object + plan.scene_displacement;
  RolloutOptions r;
  r.start = {plan.scene_start.x, plan.scene_start.y, 1.0, 0.0};
  r.goal = {plan.scene_goal.x, plan.scene_goal.y, plan.depth_ratio, plan.angle_change_deg};
  r.duration = opt.duration > 0 ? opt.duration : dmp.duration();
  r.dt = opt.dt > 0 ? opt.dt : 1.0 / plan.extracted.fps;
  plan.adapted = dmp.rollout(r);

  const CameraModel& cam = opt.camera;
  plan.fx = cam.fx.value_or(scene_size.width);
  plan.fy = cam.fy.value_or(cam.fx.value_or(scene_size.width));
  plan.cx = cam.cx.value_or((scene_size.width - 1) / 2.0);
  plan.cy = cam.cy.value_or((scene_size.height - 1) / 2.0);
  if (cam.table_distance) {
    if (!(*cam.table_distance > 0) || !(plan.fx > 0) || !(plan.fy > 0))
      throw Error("motion plan: the table distance and the focal lengths must be > 0");
    plan.table_distance = *cam.table_distance;
    plan.metric.dims = 3;
    for (int k = 0; k < plan.adapted.size(); ++k) {
      const double Z = plan.table_distance * plan.adapted.at(k, 2);
      plan.metric.push(plan.adapted.t[k], {(plan.adapted.at(k, 0) - plan.cx) * Z / plan.fx,
                                           (plan.adapted.at(k, 1) - plan.cy) * Z / plan.fy, Z});
    }
  }
  return plan;
}

}  // namespace episodic::robot

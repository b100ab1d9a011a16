#include "robot/plan_output.h"

#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "util/error.h"
#include "viz/image_grid.h"

namespace episodic::robot {

namespace {
const char* const kNames4[] = {"x", "y", "z_rel", "angle_deg"};
const char* const kMetric[] = {"X_m", "Y_m", "Z_m"};
}  // namespace

std::string trajectory_csv(const TimedPath& path, const TimedPath* metric) {
  EPISODIC_CHECK(path.dims == 2 || path.dims == 4,
                 "trajectory_csv needs a 2-D or 4-D path, got " << path.dims);
  const bool m = metric && metric->dims == 3;
  if (m) EPISODIC_CHECK(metric->size() == path.size(), "trajectory_csv: metric path of another length");
  std::string s = "t";
  for (int d = 0; d < path.dims; ++d) s += std::string(",") + kNames4[d];
  if (m)
    for (const char* n : kMetric) s += std::string(",") + n;
  s += "\n";
  char v[48];
  for (int k = 0; k < path.size(); ++k) {
    std::snprintf(v, sizeof v, "%.6f", path.t[k]);
    s += v;
    for (int d = 0; d < path.dims; ++d) {
      std::snprintf(v, sizeof v, ",%.6f", path.at(k, d));
      s += v;
    }
    if (m)
      for (int d = 0; d < 3; ++d) {
        std::snprintf(v, sizeof v, ",%.6f", metric->at(k, d));
        s += v;
      }
    s += "\n";
  }
  return s;
}

nlohmann::json trajectory_json(const TimedPath& path, const TimedPath* metric) {
  EPISODIC_CHECK(path.dims == 2 || path.dims == 4,
                 "trajectory_json needs a 2-D or 4-D path, got " << path.dims);
  const bool m = metric && metric->dims == 3 && metric->size() == path.size();
  nlohmann::json a = nlohmann::json::array();
  for (int k = 0; k < path.size(); ++k) {
    nlohmann::json p = {{"t", path.t[k]}};
    for (int d = 0; d < path.dims; ++d) p[kNames4[d]] = path.at(k, d);
    if (m)
      for (int d = 0; d < 3; ++d) p[kMetric[d]] = metric->at(k, d);
    a.push_back(p);
  }
  return a;
}

nlohmann::json plan_json(const MotionPlan& plan) {
  auto pt = [](cv::Point2d p) { return nlohmann::json{{"x", p.x}, {"y", p.y}}; };
  nlohmann::json j;
  const bool metric = plan.metric.dims == 3;
  j["units"] = {
      {"t", "seconds from the start of the motion"},
      {"x, y", "scene pixels: origin at the top-left pixel's centre, x right, y down"},
      {"z_rel", "depth relative to the object's at the start (1 = unchanged, < 1 = nearer the camera)"},
      {"angle_deg",
       "in-plane rotation from the start, degrees, positive = clockwise on screen (about the camera's "
       "optical axis, pointing into the scene)"},
  };
  if (metric)
    j["units"]["X_m, Y_m, Z_m"] =
        "metres in the camera frame (OpenCV: X right, Y down, Z forward along the optical axis); Z at the "
        "start = the table distance";
  j["camera"] = {
      {"fx", plan.fx},
      {"fy", plan.fy},
      {"cx", plan.cx},
      {"cy", plan.cy},
      {"table_distance_m", metric ? nlohmann::json(plan.table_distance) : nlohmann::json(nullptr)}};
  j["start"] = pt(plan.scene_start);
  j["goal"] = pt(plan.scene_goal);
  j["start"]["z_rel"] = 1.0;
  j["start"]["angle_deg"] = 0.0;
  j["goal"]["z_rel"] = plan.depth_ratio;
  j["goal"]["angle_deg"] = plan.angle_change_deg;
  j["displacement"] = pt(plan.scene_displacement);
  j["duration_s"] = plan.adapted.size() ? plan.adapted.t.back() : 0.0;
  j["dt_s"] = plan.adapted.size() > 1 ? plan.adapted.t[1] - plan.adapted.t[0] : 0.0;
  j["trajectory"] = trajectory_json(plan.adapted, metric ? &plan.metric : nullptr);
  const ObjectTrajectory& e = plan.extracted;
  j["demonstration"] = {
      {"frames", e.points.size()},
      {"width", e.width},
      {"height", e.height},
      {"fps", e.fps},
      {"detected_fraction", e.detected_fraction()},
      {"tracker", to_string(e.tracker)},
      {"pose_measured", e.has_pose},
      {"camera_shift_px", e.camera_shift_px},
      {"frame", "x, y: the first frame's view (camera motion removed), episode pixels"},
      {"samples", plan.demonstration.size()},
      {"first_frame", plan.first_frame},
      {"displacement", pt(plan.episode_displacement)},
      {"scale", {{"x", plan.scale_x}, {"y", plan.scale_y}}},
      {"trajectory", trajectory_json(plan.demonstration)},
  };
  nlohmann::json ex = nlohmann::json::array();
  for (const auto& p : e.points)
    ex.push_back({{"frame", p.frame},
                  {"t", p.t},
                  {"x", p.center.x},
                  {"y", p.center.y},
                  {"world_x", p.world.x},
                  {"world_y", p.world.y},
                  {"scale", p.scale},
                  {"angle_deg", p.angle_deg},
                  {"box", {p.box.x, p.box.y, p.box.width, p.box.height}},
                  {"confidence", p.confidence},
                  {"source", to_string(p.source)}});
  j["demonstration"]["extracted"] = ex;
  j["dmp"] = {{"basis_functions", plan.dmp_basis_functions},
              {"tau_s", plan.dmp_duration},
              {"alpha_x", plan.dmp_alpha_x}};
  return j;
}

namespace {

cv::Mat panel(const cv::Mat& img, int height, double& scale) {
  EPISODIC_CHECK(!img.empty() && img.type() == CV_8UC3, "render_plan needs CV_8UC3 images");
  scale = static_cast<double>(height) / img.rows;
  cv::Mat out;
  cv::resize(img, out, cv::Size(std::max(1, static_cast<int>(std::lround(img.cols * scale))), height), 0, 0,
             scale > 1 ? cv::INTER_NEAREST : cv::INTER_AREA);
  return out;
}

cv::Point to_px(cv::Point2d p, double s) {
  // Pixel centres at integer coordinates: scale about the pixel corner.
  return cv::Point(static_cast<int>(std::lround((p.x + 0.5) * s - 0.5)),
                   static_cast<int>(std::lround((p.y + 0.5) * s - 0.5)));
}

void draw_path(cv::Mat& img, const std::vector<cv::Point>& pts, cv::Scalar colour, int thickness) {
  if (pts.size() >= 2) {
    cv::polylines(img, pts, false, cv::Scalar(0, 0, 0), thickness + 2, cv::LINE_AA);
    cv::polylines(img, pts, false, colour, thickness, cv::LINE_AA);
  }
}

}  // namespace

cv::Mat render_plan(const cv::Mat& scene, const cv::Mat& episode_frame, const MotionPlan& plan,
                    const std::string& scene_caption, const std::string& episode_caption, int panel_height) {
  double ss = 1, es = 1;
  cv::Mat left = panel(scene, panel_height, ss);
  cv::Mat right = panel(episode_frame, panel_height, es);
  // The episode frame may be at another resolution than the trajectory.
  const double ex = es * episode_frame.cols / std::max(1, plan.extracted.width);

  // Left: adapted trajectory.
  std::vector<cv::Point> a;
  for (int k = 0; k < plan.adapted.size(); ++k)
    a.push_back(to_px({plan.adapted.at(k, 0), plan.adapted.at(k, 1)}, ss));
  draw_path(left, a, cv::Scalar(255, 255, 0), 2);
  if (a.size() >= 2) {
    const cv::Point tail = a[std::max<size_t>(0, a.size() - std::max<size_t>(2, a.size() / 10))];
    cv::arrowedLine(left, tail, a.back(), cv::Scalar(255, 255, 0), 2, cv::LINE_AA, 0, 0.5);
  }
  cv::circle(left, to_px(plan.scene_start, ss), 6, cv::Scalar(0, 200, 0), 2, cv::LINE_AA);
  cv::drawMarker(left, to_px(plan.scene_goal, ss), cv::Scalar(0, 0, 255), cv::MARKER_CROSS, 14, 2,
                 cv::LINE_AA);

  // Right: extracted trajectory on the episode frame.
  std::vector<cv::Point> e;
  for (const auto& p : plan.extracted.points) e.push_back(to_px(p.center, ex));
  draw_path(right, e, cv::Scalar(0, 220, 255), 2);
  for (size_t k = 0; k < plan.extracted.points.size(); ++k) {
    const auto& p = plan.extracted.points[k];
    if (p.source == PointSource::kDetected)
      cv::circle(right, e[k], 2, cv::Scalar(0, 220, 255), -1, cv::LINE_AA);
    else cv::circle(right, e[k], 3, cv::Scalar(0, 120, 255), 1, cv::LINE_AA);
  }
  if (!plan.extracted.points.empty()) {
    auto box = [&](const TrajectoryPoint& p, cv::Scalar c) {
      cv::rectangle(right, to_px({p.box.x, p.box.y}, ex),
                    to_px({p.box.x + p.box.width - 1, p.box.y + p.box.height - 1}, ex), c, 1, cv::LINE_AA);
    };
    box(plan.extracted.points.front(), cv::Scalar(0, 200, 0));
    box(plan.extracted.points.back(), cv::Scalar(0, 0, 255));
  }

  viz::GridOptions g;
  g.col_captions = {scene_caption, episode_caption};
  g.cell_height = panel_height;
  g.min_cell_px = 0;
  g.fit_column_widths = true;  // each panel at its own width
  g.margin = 0;
  g.col_caption_height = 28;
  return viz::render_image_grid({{left, right}}, g);
}

}  // namespace episodic::robot

#include "robot/act_eval.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "robot/object_match.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/parallel_for.h"
#include "util/progress.h"
#include "video/frame_sequence.h"

namespace episodic::robot {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Truth {
  // [object][frame]
  std::vector<std::vector<cv::Point2d>> c;
  std::vector<std::vector<cv::Rect2d>> box;
  std::vector<std::vector<double>> radius, angle;
};

struct ClipItem {
  std::string id;
  int class_index = 0;
  Truth truth;
};

std::vector<ClipItem> read_items(const ActEvalOptions& opt) {
  const fs::path meta_path = opt.data / "episodic-synth.json";
  std::error_code ec;
  if (!fs::exists(meta_path, ec))
    throw Error("eval act: '" + meta_path.string() +
                "' does not exist: give a folder written by `episodic dataset synth`");
  json meta;
  try {
    meta = json::parse(read_file(meta_path));
  } catch (const json::exception& e) {
    throw Error("eval act: '" + meta_path.string() + "' is corrupt: " + e.what());
  }
  const fs::path list_path = opt.data / ("something-something-v2-" + opt.split + ".json");
  json list;
  try {
    list = json::parse(read_file(list_path));
  } catch (const json::exception& e) {
    throw Error("eval act: '" + list_path.string() + "' is corrupt: " + e.what());
  }
  std::vector<std::string> ids;
  for (const auto& r : list) ids.push_back(r.at("id").get<std::string>());
  std::map<std::string, const json*> by_id;
  for (const auto& c : meta.at("clips")) by_id[c.at("id").get<std::string>()] = &c;
  std::vector<ClipItem> items;
  for (const auto& id : ids) {
    auto it = by_id.find(id);
    if (it == by_id.end())
      throw Error("eval act: clip " + id + " of '" + list_path.string() + "' has no truth in '" +
                  meta_path.string() + "'");
    const json& c = *it->second;
    ClipItem item;
    item.id = id;
    item.class_index = c.at("class_index").get<int>();
    for (const auto& obj : c.at("objects")) {
      std::vector<cv::Point2d> pc;
      std::vector<cv::Rect2d> pb;
      std::vector<double> pr, pa;
      for (const auto& f : obj) {
        if (f.size() < 8)
          throw Error("eval act: '" + meta_path.string() + "', clip " + id +
                      ": the truth has no radius and angle (" + std::to_string(f.size()) +
                      " numbers per frame, expected 8): write the dataset again with this version");
        pc.emplace_back(f[0].get<double>(), f[1].get<double>());
        pb.emplace_back(cv::Point2d(f[2].get<double>(), f[3].get<double>()),
                        cv::Point2d(f[4].get<double>(), f[5].get<double>()));
        pr.push_back(f[6].get<double>());
        pa.push_back(f[7].get<double>());
      }
      item.truth.c.push_back(pc);
      item.truth.box.push_back(pb);
      item.truth.radius.push_back(pr);
      item.truth.angle.push_back(pa);
    }
    items.push_back(std::move(item));
    if (opt.limit > 0 && static_cast<int>(items.size()) >= opt.limit) break;
  }
  if (items.empty()) throw Error("eval act: '" + list_path.string() + "' lists no clip");
  return items;
}

std::string fixed(double v, int digits) {
  if (std::isnan(v)) return "—";
  char b[32];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}
std::string f1(double v) { return fixed(v, 1); }
std::string f2(double v) { return fixed(v, 2); }

// The clip's contact sheet (act_eval.h): every 4th frame at twice its
// size, truth in green, the trajectory in red, the scene object in cyan.
void write_sheet(const fs::path& path, const std::vector<cv::Mat>& frames, const ObjectTrajectory& tr,
                 const Truth& truth, size_t obj, const SceneObjectFound& scene, const ActEvalClip& r) {
  constexpr int kZoom = 2, kEvery = 4, kPerRow = 4, kTitle = 18;
  const cv::Scalar green(0, 200, 0), red(0, 0, 255), cyan(255, 255, 0), white(255, 255, 255);
  auto z = [](cv::Point2d p) {
    return cv::Point(cv::saturate_cast<int>((p.x + 0.5) * kZoom),
                     cv::saturate_cast<int>((p.y + 0.5) * kZoom));
  };
  auto zr = [](const cv::Rect2d& b) {
    return cv::Rect(cv::Point(b.tl() * kZoom), cv::Point(b.br() * kZoom));
  };
  std::vector<cv::Mat> tiles;
  const size_t n = std::min(frames.size(), truth.c[obj].size());
  for (size_t t = 0; t < n; t += kEvery) {
    cv::Mat tile;
    cv::resize(frames[t], tile, {}, kZoom, kZoom, cv::INTER_NEAREST);
    cv::rectangle(tile, zr(truth.box[obj][t]), green, 1);
    cv::circle(tile, z(truth.c[obj][t]), 3, green, cv::FILLED);
    if (tr.found()) {
      const TrajectoryPoint& p = tr.points[t];
      cv::rectangle(tile, zr(p.box), red, 1);
      cv::circle(tile, z(p.center), 3, red, p.source == PointSource::kDetected ? cv::FILLED : 1);
    }
    if (t == 0 && scene.found()) cv::drawMarker(tile, z(scene.center), cyan, cv::MARKER_CROSS, 12, 2);
    cv::putText(tile, std::to_string(t), {4, 14}, cv::FONT_HERSHEY_SIMPLEX, 0.45, white, 1, cv::LINE_AA);
    tiles.push_back(tile);
  }
  while (tiles.size() % kPerRow) tiles.push_back(cv::Mat::zeros(tiles[0].size(), tiles[0].type()));
  std::vector<cv::Mat> rows;
  for (size_t i = 0; i < tiles.size(); i += kPerRow) {
    cv::Mat row;
    cv::hconcat(std::vector<cv::Mat>(tiles.begin() + static_cast<long>(i),
                                     tiles.begin() + static_cast<long>(i) + kPerRow),
                row);
    rows.push_back(row);
  }
  cv::Mat body, sheet;
  cv::vconcat(rows, body);
  cv::copyMakeBorder(body, sheet, kTitle, 0, 0, 0, cv::BORDER_CONSTANT, cv::Scalar(40, 40, 40));
  std::string title = "clip " + r.id + ", class " + std::to_string(r.class_index) + ": mean " +
                      f1(r.mean_error_px) + " px, scene " + f1(r.scene_error_px) + " px (" +
                      (r.scene_from.empty() ? "not found" : r.scene_from) + ")";
  if (!std::isnan(r.angle_true_deg))
    title += ", turn " + fixed(r.angle_est_deg, 0) + " / " + fixed(r.angle_true_deg, 0) + " deg";
  cv::putText(sheet, title, {4, 13}, cv::FONT_HERSHEY_SIMPLEX, 0.4, white, 1, cv::LINE_AA);
  write_atomic_with(path, [&](const fs::path& tmp) {
    if (!cv::imwrite(tmp.string(), sheet)) throw Error("eval act: cannot write '" + tmp.string() + "'");
  });
}

bool turning(int cls) { return cls == 6 || cls == 7; }
bool depth_class(int cls) { return cls == 4 || cls == 5; }

ActEvalClip score_clip(const ClipItem& item, const ActEvalOptions& opt, std::vector<double>& errors,
                       cv::Size& size) {
  const fs::path video = opt.data / "20bn-something-something-v2" / (item.id + ".webm");
  ReadFramesOptions ro;
  ro.max_side = 0;  // the source resolution
  const FrameSequence seq = read_all_frames(video, ro);
  size = seq.frames[0].size();
  const double diag = std::hypot(size.width, size.height);
  TrajectoryOptions to;
  to.tracker = opt.tracker;
  ActEvalClip r;
  r.id = item.id;
  r.class_index = item.class_index;
  r.frames = static_cast<int>(seq.frames.size());
  r.angle_est_deg = r.angle_true_deg = r.scale_est = r.scale_true = kNaN;
  const ObjectTrajectory tr = extract_object_trajectory(seq.frames, seq.fps, to);
  const int n = std::min<int>(r.frames, static_cast<int>(item.truth.c.empty() ? 0 : item.truth.c[0].size()));
  r.object_found = tr.found();
  // The truth object the trajectory follows (two-object classes).
  size_t obj = 0;
  if (tr.found()) {
    double best = 1e300;
    for (size_t o = 0; o < item.truth.c.size(); ++o) {
      double s = 0;
      for (int t = 0; t < n; ++t) s += cv::norm(tr.points[t].center - item.truth.c[o][t]);
      if (s < best) best = s, obj = o;
    }
  }
  const auto& tc = item.truth.c[obj];
  double sum = 0;
  int tracked = 0;
  for (int t = 0; t < n; ++t) {
    const double e = tr.found() ? cv::norm(tr.points[t].center - tc[t]) : diag;
    errors.push_back(e);
    sum += e;
    if (tr.found() && tr.points[t].source != PointSource::kHeld) ++tracked;
  }
  r.mean_error_px = n ? sum / n : 0;
  r.tracked_fraction = n ? static_cast<double>(tracked) / n : 0;
  // The scene: the clip's first frame.
  const SceneObjectFound so = find_recalled_object(seq.frames[0], seq.frames, tr);
  r.scene_from = so.from;
  r.scene_error_px = so.found() ? cv::norm(so.center - tc[0]) : diag;
  if (n >= 2 && turning(item.class_index)) {
    r.angle_true_deg = item.truth.angle[obj][n - 1] - item.truth.angle[obj][0];
    r.angle_est_deg = tr.found() ? tr.points[n - 1].angle_deg - tr.points[0].angle_deg : 0.0;
  }
  if (n >= 2 && depth_class(item.class_index)) {
    r.scale_true = item.truth.radius[obj][n - 1] / item.truth.radius[obj][0];
    r.scale_est = tr.found() ? tr.points[n - 1].scale / tr.points[0].scale : 1.0;
  }
  if (!opt.sheets.empty())
    write_sheet(opt.sheets / (std::string(to_string(opt.tracker)) + "-" + item.id + ".png"), seq.frames, tr,
                item.truth, obj, so, r);
  return r;
}


}  // namespace

ActEvalSummary evaluate_act(const ActEvalOptions& opt) {
  const std::vector<ClipItem> items = read_items(opt);
  if (!opt.sheets.empty()) fs::create_directories(opt.sheets);
  ActEvalSummary s;
  s.tracker = opt.tracker;
  s.data = opt.data.string();
  s.split = opt.split;
  s.clips = static_cast<int>(items.size());
  s.per_clip.resize(items.size());
  std::vector<std::vector<double>> errors(items.size());
  std::vector<cv::Size> sizes(items.size());
  std::unique_ptr<Progress> bar;
  if (opt.progress)
    bar = std::make_unique<Progress>(std::string("eval act (") + to_string(opt.tracker) + ")",
                                     static_cast<int64_t>(items.size()), "clips");
  parallel_for(items.size(), opt.threads, [&](size_t i) {
    s.per_clip[i] = score_clip(items[i], opt, errors[i], sizes[i]);
    if (bar) bar->advance(1);
  });
  if (bar) bar->finish();
  s.width = sizes[0].width;
  s.height = sizes[0].height;
  std::vector<double> all;
  int found = 0;
  double tracked = 0, frames = 0, angle_err = 0;
  int angle_ok = 0, depth_ok = 0;
  std::vector<double> scale_off;
  for (size_t i = 0; i < items.size(); ++i) {
    const ActEvalClip& c = s.per_clip[i];
    all.insert(all.end(), errors[i].begin(), errors[i].end());
    if (c.scene_error_px <= opt.found_px) ++found;
    tracked += c.tracked_fraction * c.frames;
    frames += c.frames;
    if (!std::isnan(c.angle_true_deg)) {
      ++s.turning_clips;
      const double e = std::abs(c.angle_est_deg - c.angle_true_deg);
      angle_err += e;
      if (e <= 20) ++angle_ok;
    }
    if (!std::isnan(c.scale_true)) {
      ++s.depth_clips;
      // Depth is 1 / scale: it falls when the object grows.
      const double dt = 1 / c.scale_true - 1, de = 1 / c.scale_est - 1;
      if (std::abs(de) > 0.02 && (dt > 0) == (de > 0)) ++depth_ok;
      scale_off.push_back(std::abs(std::log(c.scale_est / c.scale_true)));
    }
  }
  s.found_pct = 100.0 * found / s.clips;
  if (!all.empty()) {
    double sum = 0;
    for (double e : all) sum += e;
    s.mean_px = sum / all.size();
    std::sort(all.begin(), all.end());
    s.p90_px = all[std::min(all.size() - 1, static_cast<size_t>(std::ceil(0.9 * all.size())) - 1)];
  }
  s.tracked_pct = frames > 0 ? 100.0 * tracked / frames : 0;
  s.angle_error_deg = s.turning_clips ? angle_err / s.turning_clips : kNaN;
  s.angle_within_pct = s.turning_clips ? 100.0 * angle_ok / s.turning_clips : kNaN;
  s.depth_sign_pct = s.depth_clips ? 100.0 * depth_ok / s.depth_clips : kNaN;
  s.scale_off = kNaN;
  if (!scale_off.empty()) {
    std::sort(scale_off.begin(), scale_off.end());
    const size_t m = scale_off.size();
    s.scale_off = std::exp(m % 2 ? scale_off[m / 2] : 0.5 * (scale_off[m / 2 - 1] + scale_off[m / 2]));
  }
  return s;
}

std::string act_eval_table(const std::vector<ActEvalSummary>& rows) {
  std::string t =
      "| tracker | clips | size | scene object ≤ 10 px | mean px | p90 px | tracked | rotation error | "
      "rotation ≤ 20° | depth sign | size change off by |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& s : rows) {
    char b[512];
    std::snprintf(
        b, sizeof b, "| %s | %d | %dx%d | %s %% | %s | %s | %s %% | %s° (%d) | %s %% | %s %% (%d) | ×%s |\n",
        to_string(s.tracker), s.clips, s.width, s.height, f1(s.found_pct).c_str(), f1(s.mean_px).c_str(),
        f1(s.p90_px).c_str(), f1(s.tracked_pct).c_str(), f1(s.angle_error_deg).c_str(), s.turning_clips,
        f1(s.angle_within_pct).c_str(), f1(s.depth_sign_pct).c_str(), s.depth_clips, f2(s.scale_off).c_str());
    t += b;
  }
  return t;
}

json act_eval_json(const ActEvalSummary& s) {
  auto num = [](double v) { return std::isnan(v) ? json(nullptr) : json(v); };
  json clips = json::array();
  for (const auto& c : s.per_clip)
    clips.push_back({{"id", c.id},
                     {"class_index", c.class_index},
                     {"frames", c.frames},
                     {"object_found", c.object_found},
                     {"scene_from", c.scene_from},
                     {"scene_error_px", c.scene_error_px},
                     {"mean_error_px", c.mean_error_px},
                     {"tracked_fraction", c.tracked_fraction},
                     {"angle_est_deg", num(c.angle_est_deg)},
                     {"angle_true_deg", num(c.angle_true_deg)},
                     {"scale_est", num(c.scale_est)},
                     {"scale_true", num(c.scale_true)}});
  return {{"tracker", to_string(s.tracker)},
          {"data", s.data},
          {"split", s.split},
          {"width", s.width},
          {"height", s.height},
          {"clips", s.clips},
          {"scene_found_pct", s.found_pct},
          {"mean_px", s.mean_px},
          {"p90_px", s.p90_px},
          {"tracked_pct", s.tracked_pct},
          {"turning_clips", s.turning_clips},
          {"angle_error_deg", num(s.angle_error_deg)},
          {"angle_within_20_pct", num(s.angle_within_pct)},
          {"depth_clips", s.depth_clips},
          {"depth_sign_pct", num(s.depth_sign_pct)},
          {"scale_off_factor_median", num(s.scale_off)},
          {"per_clip", clips}};
}

}  // namespace episodic::robot

#include "data/synth.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "util/parallel_for.h"
#include "util/random.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/progress.h"
#include "video/video_writer.h"

namespace episodic {
namespace fs = std::filesystem;
using nlohmann::json;

const std::vector<SynthClass>& synth_classes() {
  static const std::vector<SynthClass> k = [] {
    std::vector<std::pair<std::string, int>> t = {
        {"Pushing [something] from left to right", 1},
        {"Pushing [something] from right to left", 1},
        {"Lifting [something] up", 1},
        {"Putting [something] down", 1},
        {"Moving [something] closer to the camera", 1},
        {"Moving [something] away from the camera", 1},
        {"Turning [something] clockwise", 1},
        {"Turning [something] counterclockwise", 1},
        {"Moving [something] and [something] closer to each other", 2},
        {"Moving [something] and [something] away from each other", 2},
        {"Shaking [something]", 1},
        {"Moving [something] in a circle", 1}};
    std::vector<SynthClass> out;
    for (auto& [tmpl, n] : t) {
      std::string name;
      for (char c : tmpl)
        if (c != '[' && c != ']') name += c;
      out.push_back({tmpl, name, n});
    }
    return out;
  }();
  return k;
}

namespace {

constexpr double kPi = 3.14159265358979323846;

// A portable generator (std distributions differ between standard
// libraries; the dataset must not).
using Rng = SplitMix64;

uint64_t mix(uint64_t a, uint64_t b) { return splitmix64(a ^ (b * 0x9e3779b97f4a7c15ull + 0x632be59bd9b4e019ull)); }

// ---- appearance families (train and validation are disjoint)

enum Shape { kRect, kTriangle, kEllipse, kHexagon, kStar, kCross, kPentagon, kDiamond };
enum Texture { kSolid, kHStripes, kChecker, kDots, kDiagonal, kRings };
enum Background { kBlobs, kGrain, kTiles, kGradient };

const char* shape_word(int s) {
  static const char* w[] = {"box", "triangle", "oval", "hexagon", "star", "cross", "pentagon", "diamond"};
  return w[s];
}
const char* texture_word(int t) {
  static const char* w[] = {"plain", "striped", "checked", "dotted", "diagonal-striped", "ringed"};
  return w[t];
}
const char* hue_word(double hue) {  // OpenCV hue 0..180
  static const char* w[] = {"red", "orange", "yellow", "lime", "green", "teal",
                            "cyan", "azure", "blue", "violet", "purple", "pink"};
  return w[static_cast<int>(hue / 15.0) % 12];
}

struct Appearance {
  int shape = 0, texture = 0;
  std::vector<cv::Point2d> poly;  // unit polygon, radius about 1
  cv::Vec3b c1, c2, marker;       // RGB
  double stripes = 4;
  double hue = 0;
  std::string words() const {
    return std::string(hue_word(hue)) + " " + texture_word(texture) + " " + shape_word(shape);
  }
};

cv::Vec3b hsv_to_rgb(double h, double s, double v) {
  cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar(h, s, v)), rgb;
  cv::cvtColor(hsv, rgb, cv::COLOR_HSV2RGB);
  return rgb.at<cv::Vec3b>(0, 0);
}

std::vector<cv::Point2d> unit_polygon(int shape, double aspect) {
  std::vector<cv::Point2d> p;
  auto regular = [&](int n, double phase, double r_in = 1.0) {
    for (int i = 0; i < n; ++i) {
      double a = phase + 2 * kPi * i / n;
      p.emplace_back(r_in * std::cos(a), r_in * std::sin(a));
    }
  };
  switch (shape) {
    case kRect:
      p = {{-1, -aspect}, {1, -aspect}, {1, aspect}, {-1, aspect}};
      break;
    case kTriangle:
      p = {{-1, 0.8}, {1, 0.8}, {0.1, -1}};
      break;
    case kEllipse:
      for (int i = 0; i < 32; ++i) p.emplace_back(std::cos(2 * kPi * i / 32), aspect * std::sin(2 * kPi * i / 32));
      break;
    case kHexagon:
      regular(6, 0.2);
      break;
    case kStar:
      for (int i = 0; i < 10; ++i) {
        double a = -kPi / 2 + kPi * i / 5, r = i % 2 ? 0.45 : 1.0;
        p.emplace_back(r * std::cos(a), r * std::sin(a));
      }
      break;
    case kCross: {
      const double w = 0.35;
      p = {{-w, -1}, {w, -1}, {w, -w}, {1, -w}, {1, w}, {w, w}, {w, 1}, {-w, 1}, {-w, w}, {-1, w}, {-1, -w}, {-w, -w}};
      break;
    }
    case kPentagon:
      regular(5, -kPi / 2);
      break;
    default:  // diamond
      p = {{0, -1}, {aspect, 0}, {0, 1}, {-aspect, 0}};
      break;
  }
  return p;
}

Appearance draw_appearance(Rng& r, bool validation) {
  static const int train_shapes[] = {kRect, kTriangle, kEllipse, kHexagon};
  static const int val_shapes[] = {kStar, kCross, kPentagon, kDiamond};
  static const int train_tex[] = {kSolid, kHStripes, kChecker};
  static const int val_tex[] = {kDots, kDiagonal, kRings};
  Appearance a;
  a.shape = validation ? val_shapes[r.below(4)] : train_shapes[r.below(4)];
  a.texture = validation ? val_tex[r.below(3)] : train_tex[r.below(3)];
  a.poly = unit_polygon(a.shape, r.uniform(0.55, 0.85));
  // Hue bands of 30 (OpenCV 0..180): training uses bands 0, 2, 4, validation 1, 3, 5.
  const int band = 2 * r.below(3) + (validation ? 1 : 0);
  a.hue = band * 30 + r.uniform(2, 28);
  const double s = r.uniform(170, 255), v = r.uniform(170, 255);
  a.c1 = hsv_to_rgb(a.hue, s, v);
  a.c2 = hsv_to_rgb(a.hue, s, v * 0.45);
  a.marker = r.chance(0.5) ? cv::Vec3b(250, 250, 250) : cv::Vec3b(15, 15, 15);
  a.stripes = r.uniform(2.0, 3.5);
  return a;
}

cv::Vec3b texture_at(const Appearance& a, double u, double v) {
  // u, v: object coordinates (unit radius); the texture turns and scales with the object.
  if (std::hypot(u - 0.45, v + 0.3) < 0.2) return a.marker;  // shows the orientation
  const double k = a.stripes;
  bool alt = false;
  switch (a.texture) {
    case kSolid: alt = false; break;
    case kHStripes: alt = static_cast<int>(std::floor((v + 2) * k)) % 2; break;
    case kChecker: alt = (static_cast<int>(std::floor((u + 2) * k)) + static_cast<int>(std::floor((v + 2) * k))) % 2; break;
    case kDots: {
      double fu = (u + 2) * k - std::floor((u + 2) * k) - 0.5, fv = (v + 2) * k - std::floor((v + 2) * k) - 0.5;
      alt = fu * fu + fv * fv < 0.09;
      break;
    }
    case kDiagonal: alt = static_cast<int>(std::floor((u + v + 4) * k)) % 2; break;
    default: alt = static_cast<int>(std::floor(std::hypot(u, v) * k * 1.5)) % 2; break;
  }
  return alt ? a.c2 : a.c1;
}

cv::Mat make_background(Rng& r, bool validation, int w, int h) {
  const int kind = validation ? (r.chance(0.5) ? kTiles : kGradient) : (r.chance(0.5) ? kBlobs : kGrain);
  const double hue = r.uniform(0, 180), sat = r.uniform(10, 70);
  const double v0 = r.uniform(70, 150), v1 = std::min(235.0, v0 + r.uniform(40, 90));
  cv::Mat t(h, w, CV_32F);  // 0..1 pattern
  if (kind == kBlobs) {
    cv::Mat small(std::max(2, h / 12), std::max(2, w / 12), CV_32F);
    for (int y = 0; y < small.rows; ++y)
      for (int x = 0; x < small.cols; ++x) small.at<float>(y, x) = static_cast<float>(r.uniform());
    cv::resize(small, t, t.size(), 0, 0, cv::INTER_CUBIC);
  } else if (kind == kGrain) {
    const double f = r.uniform(0.15, 0.4), wob = r.uniform(2, 6), ph = r.uniform(0, 6.28);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        t.at<float>(y, x) = static_cast<float>(0.5 + 0.5 * std::sin(y * f + wob * std::sin(x * 0.05 + ph)));
  } else if (kind == kTiles) {
    const int cell = 8 + r.below(10);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        bool line = (x % cell) < 2 || (y % cell) < 2;
        t.at<float>(y, x) = line ? 0.0f : static_cast<float>(0.6 + 0.4 * (((x / cell) + (y / cell)) % 2));
      }
  } else {
    const double ax = r.uniform(-1, 1), ay = r.uniform(-1, 1);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        double g = 0.5 + 0.5 * (ax * (x / double(w) - 0.5) + ay * (y / double(h) - 0.5));
        t.at<float>(y, x) = static_cast<float>(std::clamp(g + (r.uniform() < 0.08 ? 0.3 : 0.0), 0.0, 1.0));
      }
  }
  cv::Mat out(h, w, CV_8UC3);
  const cv::Vec3b lo = hsv_to_rgb(hue, sat, v0), hi = hsv_to_rgb(hue, sat, v1);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const float a = std::clamp(t.at<float>(y, x), 0.0f, 1.0f);
      cv::Vec3b& px = out.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) px[c] = static_cast<uint8_t>(lo[c] + a * (hi[c] - lo[c]));
    }
  return out;
}

// Draws the object and returns its truth (centroid of its pixels, bounding box).
ObjectTruth draw_object(cv::Mat& img, const Appearance& a, double cx, double cy, double radius,
                        double angle_deg) {
  const double th = angle_deg * kPi / 180, c = std::cos(th), s = std::sin(th);
  std::vector<cv::Point> pts;
  for (const auto& p : a.poly)
    pts.emplace_back(static_cast<int>(std::lround(cx + radius * (p.x * c - p.y * s))),
                     static_cast<int>(std::lround(cy + radius * (p.x * s + p.y * c))));
  cv::Rect bb = cv::boundingRect(pts) & cv::Rect(0, 0, img.cols, img.rows);
  ObjectTruth t;
  t.scale = static_cast<float>(radius);
  t.angle_deg = static_cast<float>(angle_deg);
  t.cx = static_cast<float>(cx), t.cy = static_cast<float>(cy);
  if (bb.area() <= 0) return t;
  cv::Mat mask = cv::Mat::zeros(bb.size(), CV_8U);
  std::vector<cv::Point> local;
  for (const auto& p : pts) local.emplace_back(p.x - bb.x, p.y - bb.y);
  cv::fillPoly(mask, std::vector<std::vector<cv::Point>>{local}, cv::Scalar(255), cv::LINE_8);
  double sx = 0, sy = 0, n = 0;
  int x0 = bb.width, y0 = bb.height, x1 = -1, y1 = -1;
  for (int y = 0; y < bb.height; ++y)
    for (int x = 0; x < bb.width; ++x) {
      if (!mask.at<uint8_t>(y, x)) continue;
      const double px = bb.x + x, py = bb.y + y;
      const double dx = px - cx, dy = py - cy;
      const double u = (dx * c + dy * s) / radius, v = (-dx * s + dy * c) / radius;
      img.at<cv::Vec3b>(bb.y + y, bb.x + x) = texture_at(a, u, v);
      sx += px, sy += py, n += 1;
      x0 = std::min(x0, x), y0 = std::min(y0, y), x1 = std::max(x1, x), y1 = std::max(y1, y);
    }
  if (n > 0) {
    t.cx = static_cast<float>(sx / n + 0.5);  // pixel centres are at +0.5
    t.cy = static_cast<float>(sy / n + 0.5);
    t.box = {static_cast<float>(bb.x + x0), static_cast<float>(bb.y + y0), static_cast<float>(bb.x + x1 + 1),
             static_cast<float>(bb.y + y1 + 1)};
  }
  return t;
}

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

struct Pose {
  double cx, cy, radius, angle;
};

}  // namespace

SynthClip render_synth_clip(const SynthClipSpec& spec) {
  const auto& classes = synth_classes();
  if (spec.class_index < 0 || spec.class_index >= static_cast<int>(classes.size()))
    throw Error("synthetic class " + std::to_string(spec.class_index) + " out of range 0.." +
                std::to_string(classes.size() - 1));
  if (spec.width < 16 || spec.height < 16)
    throw Error("synthetic clips need at least 16x16 pixels, got " + std::to_string(spec.width) + "x" +
                std::to_string(spec.height));
  if (spec.min_frames < 2 || spec.max_frames < spec.min_frames)
    throw Error("synthetic clip length range [" + std::to_string(spec.min_frames) + ", " +
                std::to_string(spec.max_frames) + "] is invalid (need 2 <= min <= max)");
  if (spec.split != "train" && spec.split != "validation")
    throw Error("synthetic split must be 'train' or 'validation', got '" + spec.split + "'");
  const bool val = spec.split == "validation";
  Rng r(mix(spec.seed, 0x5eed0000ull + static_cast<uint64_t>(spec.class_index)));
  const int W = spec.width, H = spec.height, T = spec.min_frames + r.below(spec.max_frames - spec.min_frames + 1);
  const double S = std::min(W, H);
  const int cls = spec.class_index;
  const int n_moving = classes[cls].moving_objects;

  SynthClip out;
  out.class_index = cls;
  out.class_name = classes[cls].name;
  out.template_text = classes[cls].template_text;
  const cv::Mat background = make_background(r, val, W, H);
  std::vector<Appearance> look;
  for (int i = 0; i < n_moving; ++i) look.push_back(draw_appearance(r, val));
  for (const auto& a : look) out.placeholders.push_back(a.words());

  // Motion: timing profile (onset, end) and per-class path parameters.
  const double t_on = r.uniform(0.0, 0.2), t_off = r.uniform(0.8, 1.0);
  const double base = S * r.uniform(0.11, 0.17);  // object radius
  const double angle0 = r.uniform(-25, 25);
  const double xa = r.uniform(0.15, 0.3), xb = r.uniform(0.7, 0.85);   // horizontal ends (fraction of W)
  const double ya = r.uniform(0.2, 0.32), yb = r.uniform(0.68, 0.8);   // vertical ends
  const double lane = r.uniform(0.3, 0.7), lane2 = r.uniform(0.3, 0.7); // fixed coordinate
  const double turn = r.uniform(120, 220);
  const double cycles = r.uniform(2.0, 3.0), amp = r.uniform(0.12, 0.18);
  const double ring = r.uniform(0.18, 0.26), phase0 = r.uniform(0, 2 * kPi);
  const double wobble = r.uniform(0.0, 0.015);
  auto pose = [&](int obj, double tau) -> Pose {
    const double e = smoothstep((tau - t_on) / (t_off - t_on));
    const double jx = wobble * S * std::sin(7.0 * tau + obj), jy = wobble * S * std::cos(5.0 * tau + obj);
    switch (cls) {
      case 0: return {W * (xa + (xb - xa) * e) + jx, H * lane + jy, base, angle0};
      case 1: return {W * (xb - (xb - xa) * e) + jx, H * lane + jy, base, angle0};
      case 2: return {W * lane + jx, H * (yb - (yb - ya) * e) + jy, base, angle0};
      case 3: return {W * lane + jx, H * (ya + (yb - ya) * e) + jy, base, angle0};
      case 4: return {W * lane + jx, H * lane2 + jy, base * (0.55 + 1.0 * e), angle0};
      case 5: return {W * lane + jx, H * lane2 + jy, base * (1.55 - 1.0 * e), angle0};
      case 6: return {W * lane + jx, H * lane2 + jy, base * 1.3, angle0 + turn * e};
      case 7: return {W * lane + jx, H * lane2 + jy, base * 1.3, angle0 - turn * e};
      case 8: {  // two objects converge to the middle
        const double x = obj == 0 ? xa * 0.8 + (0.42 - xa * 0.8) * e : (1 - xa * 0.8) - (0.58 - xa * 0.8) * e;
        return {W * x + jx, H * lane + jy, base * 0.8, angle0};
      }
      case 9: {  // two objects diverge from the middle
        const double x = obj == 0 ? 0.42 - (0.42 - xa * 0.8) * e : 0.58 + (0.42 - xa * 0.8) * e;
        return {W * x + jx, H * lane + jy, base * 0.8, angle0};
      }
      case 10: {  // shaking: horizontal oscillation while the motion is on
        const double on = (tau >= t_on && tau <= t_off) ? 1.0 : 0.0;
        const double ph = 2 * kPi * cycles * (tau - t_on) / (t_off - t_on);
        return {W * (0.5 + on * amp * std::sin(ph)) + jx, H * lane + jy, base, angle0};
      }
      default: {  // a full circle
        const double a = phase0 + 2 * kPi * e;
        return {W * (0.5 + ring * std::cos(a)), H * (0.5 + ring * std::sin(a)), base, angle0};
      }
    }
  };

  // A static distractor, away from the moving object's path.
  out.has_distractor = r.chance(0.5);
  Appearance dlook;
  Pose dpose{0, 0, 0, 0};
  if (out.has_distractor) {
    dlook = draw_appearance(r, val);
    dpose.radius = base * r.uniform(0.6, 0.9);
    dpose.angle = r.uniform(0, 360);
    double best = -1;
    for (int k = 0; k < 16; ++k) {  // farthest of a few candidate spots from the path
      double x = r.uniform(0.12, 0.88) * W, y = r.uniform(0.12, 0.88) * H, dmin = 1e9;
      for (int o = 0; o < n_moving; ++o)
        for (int i = 0; i <= 8; ++i) {
          Pose p = pose(o, i / 8.0);
          dmin = std::min(dmin, std::hypot(x - p.cx, y - p.cy) - p.radius);
        }
      if (dmin > best) best = dmin, dpose.cx = x, dpose.cy = y;
    }
  }

  out.video.frames = T;
  out.video.height = H;
  out.video.width = W;
  out.video.rgb.resize(out.video.frame_bytes() * T);
  out.video.source_frame_index.resize(T);
  out.objects.assign(n_moving, std::vector<ObjectTruth>(T));
  const int noise_amp = 3 + r.below(4);
  for (int t = 0; t < T; ++t) {
    cv::Mat img(H, W, CV_8UC3, out.video.frame(t));
    background.copyTo(img);
    if (out.has_distractor) {
      ObjectTruth d = draw_object(img, dlook, dpose.cx, dpose.cy, dpose.radius, dpose.angle);
      if (t == 0) out.distractor = d;
    }
    const double tau = T > 1 ? t / double(T - 1) : 0;
    for (int o = 0; o < n_moving; ++o) {
      Pose p = pose(o, tau);
      out.objects[o][t] = draw_object(img, look[o], p.cx, p.cy, p.radius, p.angle);
    }
    // Sensor noise, deterministic per frame.
    Rng nr(mix(spec.seed, 0xa11ce000ull + t));
    uint8_t* px = out.video.frame(t);
    for (size_t i = 0; i < out.video.frame_bytes(); i += 3) {
      const int d = static_cast<int>(nr.next() % (2 * noise_amp + 1)) - noise_amp;
      for (int c = 0; c < 3; ++c) px[i + c] = static_cast<uint8_t>(std::clamp(px[i + c] + d, 0, 255));
    }
    out.video.source_frame_index[t] = t;
  }
  return out;
}

// ------------------------------------------------------------------ dataset

namespace {

json options_json(const SynthDatasetOptions& o, int val_per_class) {
  return {{"generator", "episodic synthetic actions"}, {"version", 1}, {"per_class", o.per_class},
          {"val_per_class", val_per_class}, {"seed", o.seed}, {"width", o.width}, {"height", o.height},
          {"min_frames", o.min_frames}, {"max_frames", o.max_frames}, {"fps", o.fps}};
}

json truth_json(const ObjectTruth& t) {
  auto r2 = [](float v) { return std::round(v * 100) / 100; };
  return json::array({r2(t.cx), r2(t.cy), r2(t.box.x0), r2(t.box.y0), r2(t.box.x1), r2(t.box.y1)});
}

}  // namespace

SynthDatasetSummary write_synth_dataset(const SynthDatasetOptions& opt) {
  if (opt.out.empty()) throw Error("synthetic dataset needs an output folder");
  if (opt.per_class < 1) throw Error("--per-class must be at least 1, got " + std::to_string(opt.per_class));
  const int val_per_class = opt.val_per_class >= 0 ? opt.val_per_class : std::max(1, opt.per_class / 4);
  const auto& classes = synth_classes();
  const int n_classes = static_cast<int>(classes.size());
  const json options = options_json(opt, val_per_class);
  SynthDatasetSummary sum;
  sum.train = opt.per_class * n_classes;
  sum.validation = val_per_class * n_classes;

  std::error_code ec;
  const fs::path marker = opt.out / "episodic-synth.json";
  if (fs::exists(marker, ec)) {
    json old;
    try {
      old = json::parse(read_file(marker));
    } catch (const json::exception& e) {
      throw Error("'" + marker.string() + "' is corrupt: " + e.what());
    }
    if (old.value("options", json()) == options) {
      sum.up_to_date = true;
      return sum;
    }
    throw Error("'" + opt.out.string() + "' already holds a synthetic dataset made with other settings (" +
                old.value("options", json()).dump() + "); use another --out folder or delete it");
  }
  if (fs::exists(opt.out, ec) && !(fs::is_directory(opt.out, ec) && fs::is_empty(opt.out, ec)))
    throw Error("'" + opt.out.string() + "' exists and is not empty; refusing to write a dataset over it");
  // Validate the clip options once before any work.
  {
    SynthClipSpec probe;
    probe.width = opt.width, probe.height = opt.height;
    probe.min_frames = opt.min_frames, probe.max_frames = opt.max_frames;
    if (probe.min_frames < 2 || probe.max_frames < probe.min_frames)
      throw Error("synthetic clip length range [" + std::to_string(opt.min_frames) + ", " +
                  std::to_string(opt.max_frames) + "] is invalid (need 2 <= min <= max)");
    probe.max_frames = probe.min_frames;  // the shortest clip is enough to check the size
    render_synth_clip(probe);
  }

  struct Item {
    std::string id, split;
    int cls;
    uint64_t seed;
  };
  std::vector<Item> items;
  int next_id = 1;
  for (const auto& [split, count] : {std::pair<std::string, int>{"train", opt.per_class}, {"validation", val_per_class}})
    for (int k = 0; k < count; ++k)
      for (int c = 0; c < n_classes; ++c)  // classes interleaved, like the real id order
        items.push_back({std::to_string(next_id++), split, c,
                         mix(mix(opt.seed, split == "train" ? 1 : 2), static_cast<uint64_t>(c) * 100003 + k)});

  fs::path tmp = opt.out;
  tmp += ".tmp-" + std::to_string(::getpid());
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp / "20bn-something-something-v2");
  try {
    std::vector<json> records(items.size()), truths(items.size());
    Progress bar("synth", static_cast<int64_t>(items.size()), "clips");
    parallel_for(items.size(), opt.threads, [&](size_t i) {
      const Item& it = items[i];
      SynthClipSpec spec;
      spec.class_index = it.cls;
      spec.seed = it.seed;
      spec.split = it.split;
      spec.width = opt.width, spec.height = opt.height;
      spec.min_frames = opt.min_frames, spec.max_frames = opt.max_frames;
      SynthClip clip = render_synth_clip(spec);
      VideoWriteOptions wo;
      wo.fps = opt.fps;
      wo.crf = 24;
      write_video(tmp / "20bn-something-something-v2" / (it.id + ".webm"), clip.video, wo);
      // The label is the template filled with the placeholder words, lower case.
      std::string label = classes[it.cls].template_text;
      for (const auto& w : clip.placeholders) {
        auto p = label.find("[something]");
        if (p != std::string::npos) label.replace(p, 11, w);
      }
      label[0] = static_cast<char>(std::tolower(static_cast<unsigned char>(label[0])));
      records[i] = {{"id", it.id}, {"label", label}, {"template", classes[it.cls].template_text},
                    {"placeholders", clip.placeholders}};
      json objs = json::array();
      for (const auto& path : clip.objects) {
        json frames = json::array();
        for (const auto& t : path) frames.push_back(truth_json(t));
        objs.push_back(frames);
      }
      truths[i] = {{"id", it.id}, {"class_index", it.cls}, {"frames", clip.video.frames},
                   {"objects", objs}, {"distractor", clip.has_distractor ? truth_json(clip.distractor) : json()}};
      bar.advance(1);
    });
    bar.finish();
    json labels = json::object();
    for (int c = 0; c < n_classes; ++c) labels[classes[c].name] = std::to_string(c);
    json train = json::array(), validation = json::array();
    for (size_t i = 0; i < items.size(); ++i) (items[i].split == "train" ? train : validation).push_back(records[i]);
    write_file_atomic(tmp / "something-something-v2-labels.json", labels.dump(1));
    write_file_atomic(tmp / "something-something-v2-train.json", train.dump(1));
    write_file_atomic(tmp / "something-something-v2-validation.json", validation.dump(1));
    json meta = {{"options", options},
                 {"truth_format", "objects[object][frame] = [cx, cy, x0, y0, x1, y1] in pixels"},
                 {"clips", truths}};
    write_file_atomic(tmp / "episodic-synth.json", meta.dump());
    if (fs::exists(opt.out, ec)) fs::remove(opt.out);  // an empty folder
    if (opt.out.has_parent_path()) fs::create_directories(opt.out.parent_path());
    fs::rename(tmp, opt.out);
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
  return sum;
}

}  // namespace episodic

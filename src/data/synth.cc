#include "data/synth.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <map>
#include <mutex>
#include <optional>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "util/random.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace fs = std::filesystem;

uint64_t synth_mix(uint64_t a, uint64_t b) {
  return splitmix64(a ^ (b * 0x9e3779b97f4a7c15ull + 0x632be59bd9b4e019ull));
}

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

uint64_t mix(uint64_t a, uint64_t b) { return synth_mix(a, b); }

// ---- appearance families (train and validation are disjoint)

enum Shape {
  kRect,
  kTriangle,
  kEllipse,
  kHexagon,
  kStar,
  kCross,
  kPentagon,
  kDiamond,
  kTrapezoid,
  kSemicircle,
  kOctagon,
  kArrow
};
enum Texture { kSolid, kHStripes, kChecker, kDots, kDiagonal, kRings, kGrid, kWaves, kHalves };
enum Background { kBlobs, kGrain, kTiles, kGradient, kPlaid, kVBands };
// Appearance families: 0 train, 1 validation, 2 test (held out).
int family_of(const std::string& split) { return split == "train" ? 0 : split == "validation" ? 1 : 2; }

const char* shape_word(int s) {
  static const char* w[] = {"box",      "triangle", "oval",      "hexagon",   "star",    "cross",
                            "pentagon", "diamond",  "trapezoid", "half-disc", "octagon", "arrow"};
  return w[s];
}
const char* texture_word(int t) {
  static const char* w[] = {"plain",  "striped", "checked", "dotted",  "diagonal-striped",
                            "ringed", "gridded", "wavy",    "two-tone"};
  return w[t];
}
const char* hue_word(double hue) {  // OpenCV hue 0..180
  static const char* w[] = {"red",  "orange", "yellow", "lime",   "green",  "teal",
                            "cyan", "azure",  "blue",   "violet", "purple", "pink"};
  return w[static_cast<int>(hue / 15.0) % 12];
}

struct Appearance {
  int shape = 0, texture = 0;
  std::vector<cv::Point2d> poly;  // unit polygon, radius about 1
  cv::Vec3b c1, c2, marker;       // RGB
  double stripes = 4;
  double hue = 0;
  cv::Mat photo;           // photos mode: RGB square crop that textures the object
  std::string photo_word;  // the photograph it comes from, lower case
  std::string words() const {
    return std::string(hue_word(hue)) + " " +
           (photo.empty() ? texture_word(texture) : photo_word + "-textured") + " " + shape_word(shape);
  }
  // What makes two objects the same object: the shape and what covers it.
  // A photograph's colour word is its crop's mean hue, which moves with the
  // crop, so a photo-textured object is its photograph and its shape.
  std::string identity() const {
    return photo.empty() ? words() : photo_word + "-textured " + shape_word(shape);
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
    case kRect: p = {{-1, -aspect}, {1, -aspect}, {1, aspect}, {-1, aspect}}; break;
    case kTriangle: p = {{-1, 0.8}, {1, 0.8}, {0.1, -1}}; break;
    case kEllipse:
      for (int i = 0; i < 32; ++i)
        p.emplace_back(std::cos(2 * kPi * i / 32), aspect * std::sin(2 * kPi * i / 32));
      break;
    case kHexagon: regular(6, 0.2); break;
    case kStar:
      for (int i = 0; i < 10; ++i) {
        double a = -kPi / 2 + kPi * i / 5, r = i % 2 ? 0.45 : 1.0;
        p.emplace_back(r * std::cos(a), r * std::sin(a));
      }
      break;
    case kCross: {
      const double w = 0.35;
      p = {{-w, -1}, {w, -1}, {w, -w}, {1, -w}, {1, w},   {w, w},
           {w, 1},   {-w, 1}, {-w, w}, {-1, w}, {-1, -w}, {-w, -w}};
      break;
    }
    case kPentagon: regular(5, -kPi / 2); break;
    case kDiamond: p = {{0, -1}, {aspect, 0}, {0, 1}, {-aspect, 0}}; break;
    case kTrapezoid: p = {{-1, aspect}, {1, aspect}, {0.5, -aspect}, {-0.5, -aspect}}; break;
    case kSemicircle:
      for (int i = 0; i <= 16; ++i) p.emplace_back(std::cos(kPi * i / 16), -std::sin(kPi * i / 16));
      p.emplace_back(-1, 0.25);
      p.emplace_back(1, 0.25);
      break;
    case kOctagon: regular(8, kPi / 8); break;
    default:  // arrow, pointing right
      p = {{-1, -0.3}, {0.2, -0.3}, {0.2, -0.8}, {1, 0}, {0.2, 0.8}, {0.2, 0.3}, {-1, 0.3}};
      break;
  }
  return p;
}

Appearance draw_appearance(Rng& r, int family) {
  static const int shapes[3][4] = {{kRect, kTriangle, kEllipse, kHexagon},
                                   {kStar, kCross, kPentagon, kDiamond},
                                   {kTrapezoid, kSemicircle, kOctagon, kArrow}};
  static const int textures[3][3] = {
      {kSolid, kHStripes, kChecker}, {kDots, kDiagonal, kRings}, {kGrid, kWaves, kHalves}};
  Appearance a;
  a.shape = shapes[family][r.below(4)];
  a.texture = textures[family][r.below(3)];
  a.poly = unit_polygon(a.shape, r.uniform(0.55, 0.85));
  // Hue bands of 30 (OpenCV 0..180): training uses bands 0, 2, 4, validation
  // 1, 3, 5; the held-out test family any band (its shapes and textures are its own).
  const int band = family == 2 ? r.below(6) : 2 * r.below(3) + family;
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
  if (!a.photo.empty()) {  // the photograph's own detail shows the orientation; shaded to the rim
    const int n = a.photo.cols;
    const int x = std::clamp(static_cast<int>((u + 1) * 0.5 * n), 0, n - 1);
    const int y = std::clamp(static_cast<int>((v + 1) * 0.5 * n), 0, n - 1);
    const double shade = 1.0 - 0.35 * std::clamp((std::hypot(u, v) - 0.55) / 0.45, 0.0, 1.0);
    const cv::Vec3b p = a.photo.at<cv::Vec3b>(y, x);
    return {static_cast<uint8_t>(p[0] * shade), static_cast<uint8_t>(p[1] * shade),
            static_cast<uint8_t>(p[2] * shade)};
  }
  if (std::hypot(u - 0.45, v + 0.3) < 0.2) return a.marker;  // shows the orientation
  const double k = a.stripes;
  bool alt = false;
  switch (a.texture) {
    case kSolid: alt = false; break;
    case kHStripes: alt = static_cast<int>(std::floor((v + 2) * k)) % 2; break;
    case kChecker:
      alt = (static_cast<int>(std::floor((u + 2) * k)) + static_cast<int>(std::floor((v + 2) * k))) % 2;
      break;
    case kDots: {
      double fu = (u + 2) * k - std::floor((u + 2) * k) - 0.5,
             fv = (v + 2) * k - std::floor((v + 2) * k) - 0.5;
      alt = fu * fu + fv * fv < 0.09;
      break;
    }
    case kDiagonal: alt = static_cast<int>(std::floor((u + v + 4) * k)) % 2; break;
    case kRings: alt = static_cast<int>(std::floor(std::hypot(u, v) * k * 1.5)) % 2; break;
    case kGrid: {
      const double fu = (u + 2) * k - std::floor((u + 2) * k), fv = (v + 2) * k - std::floor((v + 2) * k);
      alt = fu < 0.22 || fv < 0.22;
      break;
    }
    case kWaves: alt = std::sin((v + 0.25 * std::sin(u * 6)) * k * 3) > 0; break;
    default: alt = u > 0.1 * v; break;  // two-tone halves
  }
  return alt ? a.c2 : a.c1;
}

cv::Mat make_background(Rng& r, int family, int w, int h) {
  static const int kinds[3][2] = {{kBlobs, kGrain}, {kTiles, kGradient}, {kPlaid, kVBands}};
  const int kind = kinds[family][r.chance(0.5) ? 0 : 1];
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
  } else if (kind == kPlaid) {
    const double fx = r.uniform(0.1, 0.3), fy = r.uniform(0.1, 0.3);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        t.at<float>(y, x) = static_cast<float>(0.5 + 0.25 * std::sin(x * fx) + 0.25 * std::sin(y * fy));
  } else if (kind == kVBands) {
    const int bw = 6 + r.below(12);
    std::vector<float> band(static_cast<size_t>(w / bw + 2));
    for (auto& b : band) b = static_cast<float>(r.uniform());
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) t.at<float>(y, x) = band[static_cast<size_t>(x / bw)];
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


// ---- realistic mode

// Streams of the nuisances: each draws from its own generator, so that
// switching one on leaves the clip's other draws as they were.
enum Stream : uint64_t {
  kPhotoStream = 0x9407000ull,
  kLightStream = 0x1197000ull,
  kNoiseStream = 0x4015e000ull,
  kShakeStream = 0x5ac3000ull,
  kPanStream = 0x9a4000ull,
  kHandStream = 0x4a4d000ull,
  kClutterStream = 0xc1077e0ull
};

struct Photo {
  cv::Mat rgb;  // longer side at most kPhotoSide pixels
  std::string word;
};
constexpr int kPhotoSide = 640;

// Photographs are read once per process and kept (12 images, about 10 MB).
const Photo& load_photo(const fs::path& dir, const std::string& name) {
  static std::mutex mu;
  static std::map<std::string, Photo> cache;
  const fs::path path = dir / name;
  std::lock_guard<std::mutex> lock(mu);
  auto it = cache.find(path.string());
  if (it != cache.end()) return it->second;
  std::error_code ec;
  if (!fs::exists(path, ec))
    throw Error("photograph '" + path.string() +
                "' is missing: realistic synthetic data (--realistic, --photos) needs the nature photographs "
                "of the Debian package mate-backgrounds (apt-get install mate-backgrounds; scripts/setup.sh "
                "installs it), or --photo-dir pointing at a folder with the same files");
  cv::Mat bgr = cv::imread(path.string(), cv::IMREAD_COLOR);
  if (bgr.empty()) throw Error("photograph '" + path.string() + "' cannot be decoded as an image");
  const double f = std::min(1.0, kPhotoSide / static_cast<double>(std::max(bgr.cols, bgr.rows)));
  if (f < 1.0) cv::resize(bgr, bgr, cv::Size(), f, f, cv::INTER_AREA);
  Photo p;
  cv::cvtColor(bgr, p.rgb, cv::COLOR_BGR2RGB);
  p.word = fs::path(name).stem().string();
  for (char& c : p.word) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return cache.emplace(path.string(), std::move(p)).first->second;
}

// A crop of `photo` of aspect w:h resized to w×h; `frac` of the photo's width.
cv::Mat photo_crop(Rng& r, const cv::Mat& photo, int w, int h, double frac) {
  int cw = std::max(8, static_cast<int>(photo.cols * frac));
  int ch = static_cast<int>(std::lround(cw * static_cast<double>(h) / w));
  if (ch > photo.rows)
    ch = photo.rows, cw = std::max(8, static_cast<int>(std::lround(ch * static_cast<double>(w) / h)));
  cw = std::min(cw, photo.cols);
  const int x = r.below(photo.cols - cw + 1), y = r.below(photo.rows - ch + 1);
  cv::Mat out;
  cv::resize(photo(cv::Rect(x, y, cw, ch)), out, cv::Size(w, h), 0, 0,
             cw > w ? cv::INTER_AREA : cv::INTER_LINEAR);
  if (r.chance(0.5)) cv::flip(out, out, 1);  // a mirrored scene is still a scene (never the motion)
  return out;
}

// Gives `a` a texture cropped from one of `photos` (not `avoid`, the background's).
void texture_from_photo(Rng& r, Appearance& a, const std::vector<const Photo*>& photos, int avoid) {
  int k = r.below(static_cast<int>(photos.size()));
  if (photos.size() > 1 && k == avoid)
    k = (k + 1 + r.below(static_cast<int>(photos.size()) - 1)) % static_cast<int>(photos.size());
  const Photo& p = *photos[static_cast<size_t>(k)];
  a.photo = photo_crop(r, p.rgb, 64, 64, r.uniform(0.12, 0.35));
  // Stretch the crop's contrast a little: photographs of objects fill their range.
  cv::normalize(a.photo, a.photo, 20, 235, cv::NORM_MINMAX);
  a.photo_word = p.word;
  cv::Mat hsv;
  cv::cvtColor(a.photo, hsv, cv::COLOR_RGB2HSV);
  a.hue = cv::mean(hsv)[0];
}

// Standard normal by Box–Muller from the portable generator.
double gaussian(Rng& r) {
  const double u1 = std::max(1e-12, r.uniform()), u2 = r.uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2 * kPi * u2);
}

// The arm: a limb from outside the frame to a hand at `tip`, in skin tones.
struct Arm {
  cv::Point2d base;
  cv::Vec3b skin, shadow;
  double width = 0;
};

void draw_arm(cv::Mat& img, const Arm& arm, cv::Point2d tip, cv::Point2d offset) {
  constexpr int kShift = 4;  // sub-pixel coordinates for cv::line / cv::ellipse
  auto fx = [&](cv::Point2d p) {
    return cv::Point(static_cast<int>(std::lround((p.x - offset.x) * 16)),
                     static_cast<int>(std::lround((p.y - offset.y) * 16)));
  };
  const cv::Scalar skin(arm.skin[0], arm.skin[1], arm.skin[2]),
      shadow(arm.shadow[0], arm.shadow[1], arm.shadow[2]);
  const int w = std::max(2, static_cast<int>(arm.width));
  cv::line(img, fx(arm.base), fx(tip), shadow, w + 2, cv::LINE_AA, kShift);
  cv::line(img, fx(arm.base), fx(tip), skin, w, cv::LINE_AA, kShift);
  const cv::Point2d d = tip - arm.base;
  const double len = std::max(1e-6, std::hypot(d.x, d.y));
  const cv::Point2d u(d.x / len, d.y / len);
  const double angle = std::atan2(u.y, u.x) * 180 / kPi;
  const cv::Point2d palm = tip + u * (arm.width * 0.35);
  const cv::Size axes(static_cast<int>(arm.width * 0.95 * 16), static_cast<int>(arm.width * 0.75 * 16));
  cv::ellipse(img, fx(palm), axes + cv::Size(16, 16), angle, 0, 360, shadow, cv::FILLED, cv::LINE_AA, kShift);
  cv::ellipse(img, fx(palm), axes, angle, 0, 360, skin, cv::FILLED, cv::LINE_AA, kShift);
  for (int f = -1; f <= 2; ++f) {  // fingers
    const cv::Point2d n(-u.y, u.x);
    const cv::Point2d a = palm + u * (arm.width * 0.6) + n * (f * arm.width * 0.3 - arm.width * 0.15);
    cv::line(img, fx(a), fx(a + u * (arm.width * 0.55)), skin, std::max(1, w / 4), cv::LINE_AA, kShift);
  }
}

}  // namespace

SynthNuisances realistic_nuisances() {
  SynthNuisances n;
  n.photos = true;
  n.lighting = 0.3;
  n.noise = 6;
  n.shake = 0.012;
  n.pan = 0.08;
  n.hand = 0.5;
  n.clutter = 3;
  return n;
}

const std::vector<std::string>& synth_photo_set(const std::string& split) {
  // Each set mixes greens, warm colours and a grey or blue scene, so that no
  // split is told apart by its palette alone.
  static const std::vector<std::string> train = {"Blinds.jpg",      "Dune.jpg",  "FreshFlower.jpg",
                                                 "GreenMeadow.jpg", "Storm.jpg", "Wood.jpg"};
  static const std::vector<std::string> validation = {"Aqua.jpg", "Garden.jpg", "RainDrops.jpg"};
  static const std::vector<std::string> test = {"LadyBird.jpg", "TwoWings.jpg", "YellowFlower.jpg"};
  if (split == "train") return train;
  if (split == "validation") return validation;
  if (split == "test") return test;
  throw Error("synthetic split must be 'train', 'validation' or 'test', got '" + split + "'");
}

fs::path synth_photo_dir() { return "/usr/share/backgrounds/mate/nature"; }

namespace {

void check_spec(const SynthClipSpec& spec) {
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
  if (spec.split != "train" && spec.split != "validation" && spec.split != "test")
    throw Error("synthetic split must be 'train', 'validation' or 'test', got '" + spec.split + "'");
  const SynthNuisances& nz = spec.nuisances;
  if (nz.lighting < 0 || nz.lighting > 0.9 || nz.noise < 0 || nz.noise > 64 || nz.shake < 0 ||
      nz.shake > 0.1 || nz.pan < 0 || nz.pan > 0.5 || nz.hand < 0 || nz.hand > 1 || nz.clutter < 0 ||
      nz.clutter > 12)
    throw Error(
        "synthetic nuisances out of range (lighting 0..0.9, noise 0..64, shake 0..0.1, pan 0..0.5, "
        "hand 0..1, clutter 0..12)");
}

// The moving objects' path: a timing profile (onset, end) and the class's
// path parameters, drawn from the clip's main stream.
struct Motion {
  int cls = 0, W = 0, H = 0;
  double S = 0;
  double t_on = 0, t_off = 1, base = 0, angle0 = 0;
  double xa = 0, xb = 0, ya = 0, yb = 0;  // horizontal and vertical ends (fractions of W, H)
  double lane = 0, lane2 = 0;             // the fixed coordinate
  double turn = 0, cycles = 0, amp = 0, ring = 0, phase0 = 0, wobble = 0;

  Pose pose(int obj, double tau) const {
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
  }

  // The least distance from (x, y) to the edge of a moving object, less
  // `pad`, over nine points of the path.
  double clearance(int n_moving, double x, double y, double pad) const {
    double dmin = 1e9;
    for (int o = 0; o < n_moving; ++o)
      for (int i = 0; i <= 8; ++i) {
        const Pose p = pose(o, i / 8.0);
        dmin = std::min(dmin, std::hypot(x - p.cx, y - p.cy) - p.radius - pad);
      }
    return dmin;
  }
};

Motion draw_motion(Rng& r, int cls, int W, int H) {
  Motion m;
  m.cls = cls;
  m.W = W;
  m.H = H;
  m.S = std::min(W, H);
  m.t_on = r.uniform(0.0, 0.2);
  m.t_off = r.uniform(0.8, 1.0);
  m.base = m.S * r.uniform(0.11, 0.17);  // object radius
  m.angle0 = r.uniform(-25, 25);
  m.xa = r.uniform(0.15, 0.3);
  m.xb = r.uniform(0.7, 0.85);
  m.ya = r.uniform(0.2, 0.32);
  m.yb = r.uniform(0.68, 0.8);
  m.lane = r.uniform(0.3, 0.7);
  m.lane2 = r.uniform(0.3, 0.7);
  m.turn = r.uniform(120, 220);
  m.cycles = r.uniform(2.0, 3.0);
  m.amp = r.uniform(0.12, 0.18);
  m.ring = r.uniform(0.18, 0.26);
  m.phase0 = r.uniform(0, 2 * kPi);
  m.wobble = r.uniform(0.0, 0.015);
  return m;
}

// An object that does not move: the clean data's distractor, or clutter.
struct Static {
  Appearance look;
  Pose pose;
};

// The clean data's static distractor (half the clips), away from the path.
std::optional<Static> draw_distractor(Rng& r, int fam, const Motion& m, int n_moving) {
  if (!r.chance(0.5)) return std::nullopt;
  Static d;
  d.look = draw_appearance(r, fam);
  d.pose = {0, 0, m.base * r.uniform(0.6, 0.9), 0};
  d.pose.angle = r.uniform(0, 360);
  double best = -1;
  for (int k = 0; k < 16; ++k) {  // farthest of a few candidate spots from the path
    const double x = r.uniform(0.12, 0.88) * m.W;
    const double y = r.uniform(0.12, 0.88) * m.H;
    const double dmin = m.clearance(n_moving, x, y, 0);
    if (dmin > best) best = dmin, d.pose.cx = x, d.pose.cy = y;
  }
  return d;
}

// Clutter: 1..nz.clutter static objects away from the path and each other.
std::vector<Static> draw_clutter(uint64_t seed, const SynthNuisances& nz, int fam,
                                 const std::vector<const Photo*>& photos, int bg_photo, const Motion& m,
                                 int n_moving) {
  std::vector<Static> statics;
  Rng cr(mix(seed, kClutterStream));
  const int n = 1 + cr.below(nz.clutter);
  for (int k = 0; k < n; ++k) {
    Static st;
    st.look = draw_appearance(cr, fam);
    if (nz.photos) texture_from_photo(cr, st.look, photos, bg_photo);
    st.pose.radius = m.base * cr.uniform(0.5, 1.0);
    st.pose.angle = cr.uniform(0, 360);
    double best = -1e9;
    for (int c = 0; c < 16; ++c) {
      const double x = cr.uniform(0.08, 0.92) * m.W, y = cr.uniform(0.08, 0.92) * m.H;
      double dmin = m.clearance(n_moving, x, y, st.pose.radius);
      for (const auto& other : statics)
        dmin = std::min(
            dmin, std::hypot(x - other.pose.cx, y - other.pose.cy) - other.pose.radius - st.pose.radius);
      if (dmin > best) best = dmin, st.pose.cx = x, st.pose.cy = y;
    }
    statics.push_back(std::move(st));
  }
  return statics;
}

// Adds the clean data's sensor noise to frame t: uniform in ±amp, the same
// offset on the three channels of a pixel, `lut` applied first.
void add_uniform_noise(uint8_t* px, size_t bytes, Rng nr, int amp, const uint8_t (*lut)[256]) {
  for (size_t i = 0; i < bytes; i += 3) {
    const int d = static_cast<int>(nr.next() % (2 * amp + 1)) - amp;
    for (int c = 0; c < 3; ++c)
      px[i + c] = static_cast<uint8_t>(std::clamp((lut ? lut[c][px[i + c]] : px[i + c]) + d, 0, 255));
  }
}

// The clean clips: the background, the distractor, the moving objects and
// a little noise; no nuisance drawn.
void render_clean(SynthClip& out, Rng& r, uint64_t seed, const cv::Mat& background,
                  const std::optional<Static>& distractor, const std::vector<Appearance>& look,
                  const Motion& m) {
  const int T = out.video.frames, n_moving = static_cast<int>(look.size());
  const int noise_amp = 3 + r.below(4);
  for (int t = 0; t < T; ++t) {
    cv::Mat img(out.video.height, out.video.width, CV_8UC3, out.video.frame(t));
    background.copyTo(img);
    if (distractor) {
      const Pose& p = distractor->pose;
      ObjectTruth d = draw_object(img, distractor->look, p.cx, p.cy, p.radius, p.angle);
      if (t == 0) out.distractor = d, out.distractors.push_back(d);
    }
    const double tau = T > 1 ? t / double(T - 1) : 0;
    for (int o = 0; o < n_moving; ++o) {
      const Pose p = m.pose(o, tau);
      out.objects[o][t] = draw_object(img, look[o], p.cx, p.cy, p.radius, p.angle);
    }
    // Sensor noise, deterministic per frame.
    add_uniform_noise(out.video.frame(t), out.video.frame_bytes(), Rng(mix(seed, 0xa11ce000ull + t)),
                      noise_amp, nullptr);
    out.video.source_frame_index[t] = t;
  }
}

// ---- realistic mode: every nuisance from its own stream.

// The camera: a slow pan along a random direction and a hand-held shake (a
// few incommensurate sinusoids of 0.5-3 Hz at 12 fps), in pixels of the frame.
struct Camera {
  int T = 1;
  double pan_len = 0, pan_dir = 0, shake_amp = 0;
  double f[3] = {}, phase_x[3] = {}, phase_y[3] = {};

  cv::Point2d at(int t) const {
    const double tau = T > 1 ? t / double(T - 1) : 0;
    double x = pan_len * (tau - 0.5) * std::cos(pan_dir), y = pan_len * (tau - 0.5) * std::sin(pan_dir);
    for (int k = 0; k < 3; ++k) {
      const double wk = shake_amp * (k == 0 ? 0.6 : 0.25);
      x += wk * std::sin(2 * kPi * f[k] * t + phase_x[k]);
      y += wk * std::sin(2 * kPi * f[k] * 1.3 * t + phase_y[k]);
    }
    return cv::Point2d(x, y);
  }
  /// How far the world canvas reaches past the frame on each side.
  int margin() const { return static_cast<int>(std::ceil(pan_len / 2 + shake_amp * 1.2)) + 2; }
};

Camera draw_camera(uint64_t seed, const SynthNuisances& nz, int W, double S, int T) {
  Rng pan_rng(mix(seed, kPanStream)), shake_rng(mix(seed, kShakeStream));
  Camera c;
  c.T = T;
  c.pan_len = nz.pan * W * pan_rng.uniform(0.5, 1.0);
  c.pan_dir = pan_rng.uniform(0, 2 * kPi);
  c.shake_amp = nz.shake * S * shake_rng.uniform(0.5, 1.0);
  for (int k = 0; k < 3; ++k) {
    c.f[k] = shake_rng.uniform(0.04, 0.25);
    c.phase_x[k] = shake_rng.uniform(0, 2 * kPi);
    c.phase_y[k] = shake_rng.uniform(0, 2 * kPi);
  }
  return c;
}

// The world the camera looks at, larger than the frame by the camera's reach.
cv::Mat world_canvas(const Camera& cam, Rng& photo_rng, const Photo* photo, const cv::Mat& background) {
  const int margin = cam.margin();
  const int CW = background.cols + 2 * margin, CH = background.rows + 2 * margin;
  cv::Mat canvas;
  if (photo) canvas = photo_crop(photo_rng, photo->rgb, CW, CH, photo_rng.uniform(0.4, 0.9));
  else if (margin > 2) cv::resize(background, canvas, cv::Size(CW, CH), 0, 0, cv::INTER_LINEAR);
  else cv::copyMakeBorder(background, canvas, margin, margin, margin, margin, cv::BORDER_REFLECT);
  return canvas;
}

// The arm: passes over the scene and back, or holds the (first) moving object.
struct Hand {
  bool present = false;
  Arm arm;
  bool holds = false;
  double pass_on = 0, pass_len = 1;
  cv::Point2d pass_target;

  /// Where the fingertips are at tau, or nullopt while the arm is out of the scene.
  std::optional<cv::Point2d> tip(const Motion& m, double tau) const {
    if (holds) {  // the hand's fingertips on the object, from the arm's side
      const Pose p = m.pose(0, tau);
      const cv::Point2d c(p.cx, p.cy), d = arm.base - c;
      return c + d * (0.6 * p.radius / std::max(1e-6, std::hypot(d.x, d.y)));
    }
    const double x = (tau - pass_on) / pass_len;  // reaches in, and back out
    if (!(x > 0 && x < 1)) return std::nullopt;
    const double reach = smoothstep(std::min(x, 1 - x) * 2.5);
    return arm.base + (pass_target - arm.base) * reach;
  }
};

Hand draw_hand(uint64_t seed, const SynthNuisances& nz, int W, int H, double S) {
  Rng hr(mix(seed, kHandStream));
  Hand hand;
  hand.present = nz.hand > 0 && hr.chance(nz.hand);
  if (!hand.present) return hand;
  const double h = hr.uniform(5, 22), sat = hr.uniform(60, 150), v = hr.uniform(110, 235);
  hand.arm.skin = hsv_to_rgb(h, sat, v);
  hand.arm.shadow = hsv_to_rgb(h, std::min(255.0, sat + 30), v * 0.6);
  hand.arm.width = S * hr.uniform(0.09, 0.14);
  hand.holds = hr.chance(0.5);
  // 0 bottom, 1 right, 2 left, 3 top (arms mostly come from below and the sides)
  const int edge = hr.below(4);
  const double along = hr.uniform(0.2, 0.8), out_by = hand.arm.width * 2;
  hand.arm.base = edge == 0   ? cv::Point2d(W * along, H + out_by)
                  : edge == 1 ? cv::Point2d(W + out_by, H * along)
                  : edge == 2 ? cv::Point2d(-out_by, H * along)
                              : cv::Point2d(W * along, -out_by);
  hand.pass_on = hr.uniform(0.0, 0.5);
  hand.pass_len = hr.uniform(0.35, 0.6);
  const double tx = hr.uniform(0.25, 0.75);
  hand.pass_target = {W * tx, H * hr.uniform(0.25, 0.75)};
  return hand;
}

// Exposure: a gain ramp, a slow flicker, a white-balance drift and a gamma.
struct Exposure {
  double ramp = 0, flicker = 0, fl_f = 1, fl_p = 0, wb = 0, gamma = 1, gain0 = 1;

  /// One look-up table per channel for the frame at tau.
  void tables(double tau, uint8_t lut[3][256]) const {
    const double g = std::max(0.3,
                              gain0 + ramp * (2 * tau - 1) + flicker * std::sin(2 * kPi * fl_f * tau + fl_p));
    const double ch_gain[3] = {g * (1 + wb * tau), g, g * (1 - wb * tau)};
    for (int c = 0; c < 3; ++c)
      for (int v = 0; v < 256; ++v)
        lut[c][v] = static_cast<uint8_t>(
            std::clamp(255.0 * std::pow(v / 255.0, gamma) * ch_gain[c] + 0.5, 0.0, 255.0));
  }
};

Exposure draw_exposure(uint64_t seed, double L) {
  Rng lr(mix(seed, kLightStream));
  Exposure x;
  x.ramp = L * lr.uniform(-1, 1);
  x.flicker = L * lr.uniform(0, 0.3);
  x.fl_f = lr.uniform(0.5, 2.0);
  x.fl_p = lr.uniform(0, 2 * kPi);
  x.wb = 0.5 * L * lr.uniform(-1, 1);
  x.gamma = std::exp(L * lr.uniform(-0.8, 0.8));
  x.gain0 = 1 + 0.5 * L * lr.uniform(-1, 1);
  return x;
}

// Read noise plus shot noise of standard deviation growing with the level,
// `lut` applied first.
void add_sensor_noise(uint8_t* px, size_t bytes, Rng nr, double noise, const uint8_t (*lut)[256]) {
  for (size_t i = 0; i < bytes; i += 3)
    for (int c = 0; c < 3; ++c) {
      const double v = lut[c][px[i + c]];
      const double sd = noise * (0.6 + 0.6 * std::sqrt(v / 255.0));
      px[i + c] = static_cast<uint8_t>(std::clamp(v + sd * gaussian(nr) + 0.5, 0.0, 255.0));
    }
}

// The realistic clips: the world seen through the moving camera, the static
// objects, the moving ones and the arm; then exposure and sensor noise.
void render_realistic(SynthClip& out, const SynthClipSpec& spec, const Camera& camera, const cv::Mat& canvas,
                      const std::vector<Static>& statics, const std::vector<Appearance>& look,
                      const Motion& m, const Hand& hand, const Exposure& exposure, int clean_noise) {
  const SynthNuisances& nz = spec.nuisances;
  const int T = out.video.frames, W = out.video.width, H = out.video.height;
  const int n_moving = static_cast<int>(look.size()), margin = camera.margin();
  out.has_hand = hand.present;
  out.hand_visible.assign(T, false);
  for (int t = 0; t < T; ++t) {
    const double tau = T > 1 ? t / double(T - 1) : 0;
    const cv::Point2d cam = camera.at(t);
    cv::Mat img(H, W, CV_8UC3, out.video.frame(t));
    const cv::Matx23d view(1, 0, margin + cam.x, 0, 1, margin + cam.y);
    cv::warpAffine(canvas, img, view, img.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                   cv::BORDER_REFLECT);
    for (const Static& st : statics) {
      ObjectTruth d = draw_object(img, st.look, st.pose.cx - cam.x, st.pose.cy - cam.y, st.pose.radius,
                                  st.pose.angle);
      if (t == 0) out.distractors.push_back(d);
    }
    for (int o = 0; o < n_moving; ++o) {
      const Pose p = m.pose(o, tau);
      out.objects[o][t] = draw_object(img, look[o], p.cx - cam.x, p.cy - cam.y, p.radius, p.angle);
    }
    if (hand.present)
      if (const std::optional<cv::Point2d> tip = hand.tip(m, tau)) {
        draw_arm(img, hand.arm, *tip, cam);
        // In view when the hand is: its tip within the frame grown by the arm's width.
        const cv::Point2d v = *tip - cam;
        const double aw = hand.arm.width;
        out.hand_visible[t] = v.x > -aw && v.x < W + aw && v.y > -aw && v.y < H + aw;
      }
    // Exposure then sensor noise, through one look-up table per channel.
    uint8_t lut[3][256];
    exposure.tables(tau, lut);
    const Rng nr(mix(spec.seed, kNoiseStream + static_cast<uint64_t>(t)));
    if (nz.noise > 0) add_sensor_noise(out.video.frame(t), out.video.frame_bytes(), nr, nz.noise, lut);
    else add_uniform_noise(out.video.frame(t), out.video.frame_bytes(), nr, clean_noise, lut);
    out.video.source_frame_index[t] = t;
  }
  if (!out.distractors.empty()) out.distractor = out.distractors.front();
}

}  // namespace

SynthClip render_synth_clip(const SynthClipSpec& spec) {
  check_spec(spec);
  const auto& classes = synth_classes();
  const int fam = family_of(spec.split);
  const SynthNuisances& nz = spec.nuisances;
  // The photographs of this split's set, before any drawing.
  std::vector<const Photo*> photos;
  if (nz.photos) {
    const fs::path dir = spec.photo_dir.empty() ? synth_photo_dir() : spec.photo_dir;
    for (const auto& name : synth_photo_set(spec.split)) photos.push_back(&load_photo(dir, name));
  }
  const int cls = spec.class_index;
  Rng r(mix(spec.seed, 0x5eed0000ull + static_cast<uint64_t>(cls)));
  const int W = spec.width, H = spec.height,
            T = spec.min_frames + r.below(spec.max_frames - spec.min_frames + 1);
  const int n_moving = classes[cls].moving_objects;

  SynthClip out;
  out.class_index = cls;
  out.class_name = classes[cls].name;
  out.template_text = classes[cls].template_text;
  const cv::Mat background = make_background(r, fam, W, H);
  std::vector<Appearance> look;
  for (int i = 0; i < n_moving; ++i) look.push_back(draw_appearance(r, fam));
  // Photos mode: the background and the objects' textures from photographs.
  Rng photo_rng(mix(spec.seed, kPhotoStream + static_cast<uint64_t>(cls)));
  const int bg_photo = nz.photos ? photo_rng.below(static_cast<int>(photos.size())) : -1;
  if (nz.photos)
    for (auto& a : look) texture_from_photo(photo_rng, a, photos, bg_photo);
  for (const auto& a : look) {
    out.placeholders.push_back(a.words());
    out.object_names.push_back(a.identity());
  }
  const Motion motion = draw_motion(r, cls, W, H);
  std::optional<Static> distractor = draw_distractor(r, fam, motion, n_moving);
  out.has_distractor = distractor.has_value();

  out.video.frames = T;
  out.video.height = H;
  out.video.width = W;
  out.video.rgb.resize(out.video.frame_bytes() * T);
  out.video.source_frame_index.resize(T);
  out.objects.assign(n_moving, std::vector<ObjectTruth>(T));
  if (!nz.any()) {
    render_clean(out, r, spec.seed, background, distractor, look, motion);
    return out;
  }
  const Camera camera = draw_camera(spec.seed, nz, W, motion.S, T);
  const cv::Mat canvas = world_canvas(
      camera, photo_rng, nz.photos ? photos[static_cast<size_t>(bg_photo)] : nullptr, background);
  std::vector<Static> statics;
  if (nz.clutter > 0) {
    statics = draw_clutter(spec.seed, nz, fam, photos, bg_photo, motion, n_moving);
  } else if (distractor) {  // the clean data's one distractor
    if (nz.photos) texture_from_photo(photo_rng, distractor->look, photos, bg_photo);
    statics.push_back(*distractor);
  }
  out.has_distractor = !statics.empty();
  const Hand hand = draw_hand(spec.seed, nz, W, H, motion.S);
  const Exposure exposure = draw_exposure(spec.seed, nz.lighting);
  const int clean_noise = 3 + r.below(4);
  render_realistic(out, spec, camera, canvas, statics, look, motion, hand, exposure, clean_noise);
  return out;
}

}  // namespace episodic

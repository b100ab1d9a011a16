// episodic/robot/test_scene.h — synthetic actions with a known object path,
// drawn with OpenCV, for the robot component's tests (test-only, header-only).
//
// Usage:
//   episodic::robot::testing::SceneSpec spec;
//   spec.action = episodic::robot::testing::Action::kTranslate;
//   spec.distractor = true;
//   auto scene = episodic::robot::testing::make_scene(spec);
//   // scene.frames[i] (CV_8UC3 BGR, 128x128), scene.truth[i] = object centre
//
// The background is a fixed random texture; the object is a striped,
// rotated rectangle (sub-pixel drawing) whose centre, size and angle follow
// the action with a smooth (minimum-jerk) time profile; an optional static
// distractor of another colour stays put.
#pragma once

#include <cmath>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace episodic::robot::testing {

enum class Action { kTranslate, kLift, kApproach, kRotate };

struct SceneSpec {
  Action action = Action::kTranslate;
  int size = 128;  ///< frame width = height
  int frames = 48;
  bool distractor = false;
  /// Frames at the start during which the object rests (part of `frames`).
  int rest_frames = 0;
  unsigned seed = 7;
  /// Added to the background's B, G, R (tells scenes apart at a glance).
  cv::Scalar tint{0, 0, 0};
  /// A skin-coloured arm reaches in from the bottom edge, pushes the object
  /// (kTranslate only) and leaves again: the object rests for the first and
  /// last quarter, the arm moves all the time.
  bool hand = false;
  /// A static grey bar in front of the object's path (kTranslate), hiding
  /// it for a few frames.
  bool occluder = false;
  /// Gaussian pixel noise (sigma, grey levels) on every frame, like a camera.
  double noise = 0.0;
  /// For kTranslate: start and end of the centre.
  cv::Point2d from{30, 70}, to{96, 56};
};

struct Scene {
  std::vector<cv::Mat> frames;     ///< CV_8UC3 BGR
  std::vector<cv::Point2d> truth;  ///< object centre per frame, pixels
  std::vector<cv::Size2d> sizes;   ///< object size per frame
};

/// 0 -> 0, 1 -> 1, zero velocity and acceleration at both ends.
inline double min_jerk(double s) {
  s = std::min(1.0, std::max(0.0, s));
  return s * s * s * (10 - 15 * s + 6 * s * s);
}

inline cv::Mat texture(int size, unsigned seed) {
  cv::RNG rng(seed);
  cv::Mat noise(size, size, CV_8UC3);
  rng.fill(noise, cv::RNG::UNIFORM, cv::Scalar(60, 80, 60), cv::Scalar(150, 170, 140));
  cv::Mat bg;
  cv::GaussianBlur(noise, bg, {0, 0}, 1.2);
  // A few fixed lines, like the edges of a table or a shelf.
  for (int i = 0; i < 6; ++i) {
    cv::Point a(rng.uniform(0, size), rng.uniform(0, size));
    cv::Point b(rng.uniform(0, size), rng.uniform(0, size));
    cv::line(bg, a, b, cv::Scalar(rng.uniform(40, 180), rng.uniform(40, 180), rng.uniform(40, 180)), 1,
             cv::LINE_AA);
  }
  return bg;
}

// A filled rotated rectangle with stripes, drawn with 4 bits of sub-pixel precision.
inline void draw_object(cv::Mat& img, cv::Point2d c, cv::Size2d sz, double angle_deg, cv::Scalar colour,
                        cv::Scalar stripe) {
  const int shift = 4;
  const double k = 1 << shift;
  cv::RotatedRect r(cv::Point2f(static_cast<float>(c.x), static_cast<float>(c.y)),
                    cv::Size2f(static_cast<float>(sz.width), static_cast<float>(sz.height)),
                    static_cast<float>(angle_deg));
  cv::Point2f v[4];
  r.points(v);
  std::vector<cv::Point> poly;
  for (auto& p : v)
    poly.emplace_back(static_cast<int>(std::lround(p.x * k)), static_cast<int>(std::lround(p.y * k)));
  cv::fillConvexPoly(img, poly, colour, cv::LINE_8, shift);
  // Stripe through the middle along the long side.
  const double a = angle_deg * CV_PI / 180.0;
  const cv::Point2d u(std::cos(a), std::sin(a));
  const cv::Point2d p0 = c - u * (sz.width * 0.35), p1 = c + u * (sz.width * 0.35);
  cv::line(img, cv::Point(static_cast<int>(std::lround(p0.x * k)), static_cast<int>(std::lround(p0.y * k))),
           cv::Point(static_cast<int>(std::lround(p1.x * k)), static_cast<int>(std::lround(p1.y * k))),
           stripe, 2, cv::LINE_8, shift);
}

inline Scene make_scene(const SceneSpec& spec) {
  Scene s;
  cv::Mat bg = texture(spec.size, spec.seed);
  bg += spec.tint;
  const double S = spec.size;
  for (int f = 0; f < spec.frames; ++f) {
    const int moving = std::max(1, spec.frames - 1 - spec.rest_frames);
    double u = min_jerk(static_cast<double>(f - spec.rest_frames) / moving);
    const double phase = static_cast<double>(f) / std::max(1, spec.frames - 1);
    if (spec.hand) u = min_jerk((phase - 0.25) / 0.5);
    cv::Point2d c;
    cv::Size2d sz(22, 14);
    double angle = 10;
    switch (spec.action) {
      case Action::kTranslate: c = spec.from + (spec.to - spec.from) * u; break;
      case Action::kLift:
        c = cv::Point2d(0.5 * S, 0.75 * S - 0.45 * S * u);
        sz = cv::Size2d(22 * (1 + 0.15 * u), 14 * (1 + 0.15 * u));
        break;
      case Action::kApproach:
        c = cv::Point2d(0.45 * S + 0.1 * S * u, 0.5 * S + 0.05 * S * u);
        sz = cv::Size2d(14 + 26 * u, 9 + 17 * u);
        break;
      case Action::kRotate:
        c = cv::Point2d(0.55 * S, 0.5 * S);
        sz = cv::Size2d(30, 12);
        angle = 10 + 150 * u;
        break;
    }
    // Sizes above are for 128 px frames.
    sz = cv::Size2d(sz.width * S / 128, sz.height * S / 128);
    cv::Mat img = bg.clone();
    if (spec.distractor)
      draw_object(img, {0.22 * S, 0.25 * S}, {18 * S / 128, 18 * S / 128}, 30, cv::Scalar(200, 60, 30),
                  cv::Scalar(250, 200, 40));
    draw_object(img, c, sz, angle, cv::Scalar(30, 40, 220), cv::Scalar(40, 220, 240));
    if (spec.hand) {
      // The hand touches the object's trailing side while pushing.
      const cv::Point2d dir = (spec.to - spec.from) / std::max(1e-9, cv::norm(spec.to - spec.from));
      const cv::Point2d contact = c - dir * (sz.width / 2 + 5 * S / 128);
      const cv::Point2d rest(contact.x - 0.1 * S, S + 10);
      double reach = 1.0;  // 0 = out of view, 1 = at the object
      if (phase < 0.25) reach = min_jerk(phase / 0.25);
      else if (phase > 0.75) reach = 1.0 - min_jerk((phase - 0.75) / 0.25);
      const cv::Point2d hand = rest + (contact - rest) * reach;
      const cv::Point2d shoulder(hand.x - 0.15 * S, S + 30);
      cv::line(img, shoulder, hand, cv::Scalar(120, 160, 215), static_cast<int>(8 * S / 128), cv::LINE_AA);
      cv::circle(img, hand, static_cast<int>(6 * S / 128), cv::Scalar(110, 150, 210), -1, cv::LINE_AA);
    }
    if (spec.occluder) {
      const double xm = 0.5 * (spec.from.x + spec.to.x);
      cv::rectangle(img, cv::Point2d(xm - 0.07 * S, 0.2 * S), cv::Point2d(xm + 0.07 * S, 0.8 * S),
                    cv::Scalar(150, 150, 150), -1);
    }
    if (spec.noise > 0) {
      cv::Mat n(img.size(), CV_16SC3);
      cv::RNG rng(spec.seed * 1000 + f);
      rng.fill(n, cv::RNG::NORMAL, 0, spec.noise);
      cv::Mat i16;
      img.convertTo(i16, CV_16SC3);
      i16 += n;
      i16.convertTo(img, CV_8UC3);
    }
    s.frames.push_back(img);
    s.truth.push_back(c);
    s.sizes.push_back(sz);
  }
  return s;
}

}  // namespace episodic::robot::testing

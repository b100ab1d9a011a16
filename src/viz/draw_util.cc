#include "viz/draw_util.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic::viz {

cv::Scalar palette_colour(int i) {
  // tab10 in RGB, converted to BGR below.
  static const int kRgb[10][3] = {{31, 119, 180},  {255, 127, 14}, {44, 160, 44},   {214, 39, 40},
                                  {148, 103, 189}, {140, 86, 75},  {227, 119, 194}, {127, 127, 127},
                                  {188, 189, 34},  {23, 190, 207}};
  const int k = ((i % 10) + 10) % 10;
  return cv::Scalar(kRgb[k][2], kRgb[k][1], kRgb[k][0]);
}

cv::Size text_size(const std::string& text, double scale, int thickness) {
  int baseline = 0;
  cv::Size s = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, thickness, &baseline);
  return {s.width, s.height + baseline};
}

double font_scale_for_height(double pixel_height) {
  // Hershey simplex: cap height ≈ 22 px at scale 1, plus ~10 px descender.
  return pixel_height / 30.0;
}

void draw_text(cv::Mat& img, const std::string& text, cv::Point org, double scale, const cv::Scalar& colour,
               int thickness) {
  cv::putText(img, text, org, cv::FONT_HERSHEY_SIMPLEX, scale, colour, thickness, cv::LINE_AA);
}

void draw_text_vertical(cv::Mat& img, const std::string& text, cv::Point top_left, double scale,
                        const cv::Scalar& colour, int thickness) {
  int baseline = 0;
  cv::Size s = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, thickness, &baseline);
  if (s.width <= 0) return;
  cv::Mat box(s.height + baseline + 2, s.width + 2, img.type(), kWhite);
  // Render on a copy of the background so anti-aliasing blends correctly.
  cv::Mat rotated_bg;
  cv::Rect target(top_left.x, top_left.y, box.rows, box.cols);
  cv::Rect clipped = target & cv::Rect(0, 0, img.cols, img.rows);
  if (clipped.empty()) return;
  if (clipped == target) {
    cv::rotate(img(target), box, cv::ROTATE_90_CLOCKWISE);
  }
  cv::putText(box, text, {1, s.height + 1}, cv::FONT_HERSHEY_SIMPLEX, scale, colour, thickness, cv::LINE_AA);
  cv::Mat out;
  cv::rotate(box, out, cv::ROTATE_90_COUNTERCLOCKWISE);
  cv::Rect src(clipped.x - target.x, clipped.y - target.y, clipped.width, clipped.height);
  out(src).copyTo(img(clipped));
}

std::string fit_text(const std::string& text, double scale, int max_px) {
  if (text_size(text, scale).width <= max_px) return text;
  std::string t = text;
  while (!t.empty() && text_size(t + "..", scale).width > max_px) t.pop_back();
  return t.empty() ? t : t + "..";
}

std::string format_tick(double v) {
  if (v == 0.0) return "0";
  char buf[32];
  const double a = std::fabs(v);
  if (a >= 1e5 || a < 1e-3) {
    std::snprintf(buf, sizeof buf, "%.0e", v);
  } else {
    std::snprintf(buf, sizeof buf, "%.4g", v);
  }
  return buf;
}

void save_png(const cv::Mat& img, const std::filesystem::path& path) {
  if (img.empty()) throw Error("cannot write '" + path.string() + "': empty image");
  write_atomic_with(path, [&](const std::filesystem::path& tmp) {
    bool ok = false;
    try {
      ok = cv::imwrite(tmp.string(), img);
    } catch (const cv::Exception& e) {
      throw Error("cannot write '" + path.string() + "': " + e.what());
    }
    if (!ok) throw Error("cannot write '" + path.string() + "': PNG encoding failed");
  });
}

}  // namespace episodic::viz

#include "viz/line_chart.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <limits>

#include "util/error.h"
#include "viz/draw_util.h"

namespace episodic::viz {

cv::Point2d ChartLayout::to_pixel(double x, double y) const {
  const double yv = log_y ? std::log10(y) : y;
  const double fx = (x - x_min) / (x_max - x_min);
  const double fy = (yv - y_min) / (y_max - y_min);
  return {plot.x + fx * plot.width, plot.y + plot.height - fy * plot.height};
}

std::vector<double> nice_ticks(double lo, double hi, int target) {
  std::vector<double> ticks;
  if (!(hi > lo) || !std::isfinite(lo) || !std::isfinite(hi)) return ticks;
  const double raw = (hi - lo) / std::max(1, target);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    step = m * mag;
    if (step >= raw) break;
  }
  const double first = std::ceil(lo / step - 1e-9) * step;
  for (double v = first; v <= hi + step * 1e-9; v += step) {
    ticks.push_back(std::fabs(v) < step * 1e-9 ? 0.0 : v);
    if (ticks.size() > 100) break;
  }
  return ticks;
}

namespace {

bool usable(double y, bool log_y) { return std::isfinite(y) && (!log_y || y > 0); }

void draw_segment(cv::Mat& img, cv::Point2d a, cv::Point2d b, const cv::Scalar& c, LineStyle st,
                  double& dash_phase) {
  constexpr int kShift = 4;  // sub-pixel precision for cv::line
  auto fp = [](cv::Point2d p) {
    return cv::Point(cvRound(p.x * (1 << kShift)), cvRound(p.y * (1 << kShift)));
  };
  if (st == LineStyle::kSolid) {
    cv::line(img, fp(a), fp(b), c, 2, cv::LINE_AA, kShift);
    return;
  }
  constexpr double kOn = 8, kOff = 5;
  const double len = cv::norm(b - a);
  double t = 0;
  while (t < len) {
    const double period_pos = std::fmod(dash_phase, kOn + kOff);
    const bool on = period_pos < kOn;
    const double remaining = on ? kOn - period_pos : kOn + kOff - period_pos;
    const double step = std::min(remaining, len - t);
    if (on) {
      cv::Point2d p0 = a + (b - a) * (t / len), p1 = a + (b - a) * ((t + step) / len);
      cv::line(img, fp(p0), fp(p1), c, 2, cv::LINE_AA, kShift);
    }
    t += step;
    dash_phase += step;
  }
}

}  // namespace

cv::Mat render_line_chart(const std::vector<Series>& series, const LineChartOptions& opt,
                          ChartLayout* layout_out) {
  if (opt.width < 200 || opt.height < 150)
    throw Error("line chart '" + opt.title + "': image " + std::to_string(opt.width) + "x" +
                std::to_string(opt.height) + " is too small (need at least 200x150)");
  for (const Series& s : series) {
    if (s.x.size() != s.y.size())
      throw Error("line chart '" + opt.title + "': series '" + s.name + "' has " +
                  std::to_string(s.x.size()) + " x values but " + std::to_string(s.y.size()) + " y values");
    if (!s.band.empty() && s.band.size() != s.y.size())
      throw Error("line chart '" + opt.title + "': series '" + s.name + "' has a band of " +
                  std::to_string(s.band.size()) + " values, expected " + std::to_string(s.y.size()));
  }
  const bool log_y = opt.log_y;
  auto tr = [&](double y) { return log_y ? std::log10(y) : y; };

  // Data ranges (bands included).
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const Series& s : series) {
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !usable(s.y[i], log_y)) continue;
      x0 = std::min(x0, s.x[i]);
      x1 = std::max(x1, s.x[i]);
      double lo = s.y[i], hi = s.y[i];
      if (!s.band.empty() && std::isfinite(s.band[i])) {
        lo -= std::fabs(s.band[i]);
        hi += std::fabs(s.band[i]);
      }
      if (usable(lo, log_y)) y0 = std::min(y0, tr(lo));
      y1 = std::max(y1, tr(hi));
      y0 = std::min(y0, tr(s.y[i]));
    }
  }
  if (!std::isfinite(x0)) x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  if (x1 <= x0) x0 -= 0.5, x1 += 0.5;
  if (y1 <= y0) {
    const double d = std::max(std::fabs(y0) * 0.1, 0.5);
    y0 -= d, y1 += d;
  } else {
    const double m = (y1 - y0) * 0.05;
    y0 -= m, y1 += m;
  }
  if (std::isfinite(opt.x_min)) x0 = opt.x_min;
  if (std::isfinite(opt.x_max)) x1 = opt.x_max;
  if (std::isfinite(opt.y_min)) y0 = tr(opt.y_min);
  if (std::isfinite(opt.y_max)) y1 = tr(opt.y_max);
  if (!(x1 > x0) || !(y1 > y0)) throw Error("line chart '" + opt.title + "': empty axis range");

  const double fs = 0.45;  // tick font
  const std::vector<double> xt = nice_ticks(x0, x1, std::max(3, opt.width / 110));
  std::vector<double> yt;
  if (log_y) {
    for (double e = std::ceil(y0 - 1e-9); e <= y1 + 1e-9; e += 1) yt.push_back(e);
    if (yt.size() < 3) {  // short range: 1, 2, 5 per decade
      yt.clear();
      for (double e = std::floor(y0); e <= y1; e += 1)
        for (double m : {1.0, 2.0, 5.0}) {
          const double v = e + std::log10(m);
          if (v >= y0 - 1e-9 && v <= y1 + 1e-9) yt.push_back(v);
        }
    }
  } else {
    yt = nice_ticks(y0, y1, std::max(3, opt.height / 80));
  }
  auto ylabel_of = [&](double v) { return format_tick(log_y ? std::pow(10.0, v) : v); };
  int ytick_w = 0;
  for (double v : yt) ytick_w = std::max(ytick_w, text_size(ylabel_of(v), fs).width);

  const int top = opt.title.empty() ? 15 : 40;
  const int left = 12 + (opt.y_label.empty() ? 0 : 24) + ytick_w + 8;
  const int bottom = 30 + (opt.x_label.empty() ? 0 : 24);
  const int right = 20;
  ChartLayout L;
  L.plot = cv::Rect(left, top, opt.width - left - right, opt.height - top - bottom);
  L.x_min = x0, L.x_max = x1, L.y_min = y0, L.y_max = y1, L.log_y = log_y;
  if (L.plot.width < 50 || L.plot.height < 50)
    throw Error("line chart '" + opt.title + "': no room for the plot area");

  cv::Mat img(opt.height, opt.width, CV_8UC3, kWhite);
  auto px_x = [&](double x) { return L.plot.x + (x - x0) / (x1 - x0) * L.plot.width; };
  auto px_y = [&](double yv) { return L.plot.y + L.plot.height - (yv - y0) / (y1 - y0) * L.plot.height; };

  // Grid and ticks.
  for (double v : xt) {
    const int x = cvRound(px_x(v));
    cv::line(img, {x, L.plot.y}, {x, L.plot.br().y}, kGrid, 1);
    cv::line(img, {x, L.plot.br().y}, {x, L.plot.br().y + 5}, kBlack, 1);
    const std::string t = format_tick(v);
    const cv::Size ts = text_size(t, fs);
    draw_text(img, t, {x - ts.width / 2, L.plot.br().y + 8 + ts.height - 4}, fs, kBlack);
  }
  for (double v : yt) {
    const int y = cvRound(px_y(v));
    cv::line(img, {L.plot.x, y}, {L.plot.br().x, y}, kGrid, 1);
    cv::line(img, {L.plot.x - 5, y}, {L.plot.x, y}, kBlack, 1);
    const std::string t = ylabel_of(v);
    const cv::Size ts = text_size(t, fs);
    draw_text(img, t, {L.plot.x - 8 - ts.width, y + ts.height / 2 - 3}, fs, kBlack);
  }

  // Bands first (under the lines), blended on an overlay.
  cv::Mat clip_img = img(L.plot);
  for (size_t si = 0; si < series.size(); ++si) {
    const Series& s = series[si];
    if (s.band.empty()) continue;
    const cv::Scalar c = s.colour[0] < 0 ? palette_colour(static_cast<int>(si)) : s.colour;
    cv::Mat overlay = img.clone();
    // Each run of consecutive usable points gets one polygon.
    std::vector<cv::Point> upper, lower;
    auto flush = [&] {
      if (upper.size() >= 2) {
        std::vector<cv::Point> poly = upper;
        poly.insert(poly.end(), lower.rbegin(), lower.rend());
        cv::fillPoly(overlay, std::vector<std::vector<cv::Point>>{poly}, c, cv::LINE_AA);
      }
      upper.clear();
      lower.clear();
    };
    for (size_t i = 0; i < s.x.size(); ++i) {
      const double b = std::isfinite(s.band[i]) ? std::fabs(s.band[i]) : 0.0;
      if (!std::isfinite(s.x[i]) || !usable(s.y[i], log_y)) {
        flush();
        continue;
      }
      const double hi = s.y[i] + b;
      const double lo = usable(s.y[i] - b, log_y) ? s.y[i] - b : std::pow(10.0, y0);
      upper.emplace_back(cvRound(px_x(s.x[i])), cvRound(px_y(tr(hi))));
      lower.emplace_back(cvRound(px_x(s.x[i])), cvRound(px_y(tr(lo))));
    }
    flush();
    cv::Mat blended;
    cv::addWeighted(overlay(L.plot), opt.band_alpha, img(L.plot), 1.0 - opt.band_alpha, 0, blended);
    blended.copyTo(clip_img);
  }

  // Lines, drawn into the plot area only (clipped at its border).
  cv::Mat plot_img = img(L.plot).clone();
  const cv::Mat before_lines = plot_img.clone();
  for (size_t si = 0; si < series.size(); ++si) {
    const Series& s = series[si];
    const cv::Scalar c = s.colour[0] < 0 ? palette_colour(static_cast<int>(si)) : s.colour;
    double phase = 0;
    bool have_prev = false;
    cv::Point2d prev;
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !usable(s.y[i], log_y)) {
        have_prev = false;
        continue;
      }
      cv::Point2d p(px_x(s.x[i]) - L.plot.x, px_y(tr(s.y[i])) - L.plot.y);
      if (have_prev) draw_segment(plot_img, prev, p, c, s.style, phase);
      if (s.markers) cv::circle(plot_img, cv::Point(cvRound(p.x), cvRound(p.y)), 4, c, -1, cv::LINE_AA);
      prev = p;
      have_prev = true;
    }
  }
  plot_img.copyTo(img(L.plot));
  cv::rectangle(img, L.plot, kBlack, 1);

  // Titles.
  if (!opt.title.empty()) {
    const double tfs = 0.65;
    const std::string t = fit_text(opt.title, tfs, opt.width - 20);
    const cv::Size ts = text_size(t, tfs, 2);
    draw_text(img, t, {(opt.width - ts.width) / 2, 27}, tfs, kBlack, 2);
  }
  if (!opt.x_label.empty()) {
    const double lfs = 0.55;
    const cv::Size ts = text_size(opt.x_label, lfs);
    draw_text(img, opt.x_label, {L.plot.x + (L.plot.width - ts.width) / 2, opt.height - 10}, lfs, kBlack);
  }
  if (!opt.y_label.empty()) {
    const double lfs = 0.55;
    const cv::Size ts = text_size(opt.y_label, lfs);
    draw_text_vertical(img, opt.y_label, {8, L.plot.y + (L.plot.height - ts.width) / 2}, lfs, kBlack);
  }

  // Legend.
  std::vector<size_t> named;
  for (size_t i = 0; i < series.size(); ++i)
    if (!series[i].name.empty()) named.push_back(i);
  if (opt.legend && !named.empty()) {
    const double lfs = 0.45;
    int w = 0;
    for (size_t i : named) w = std::max(w, text_size(series[i].name, lfs).width);
    w = std::min(w, L.plot.width / 2);
    const int row_h = 18, sample_w = 28;
    const int bw = w + sample_w + 14, bh = static_cast<int>(named.size()) * row_h + 8;
    // The corner whose box covers the fewest pixels the lines drew.
    cv::Mat ink;
    cv::absdiff(plot_img, before_lines, ink);
    cv::cvtColor(ink, ink, cv::COLOR_BGR2GRAY);
    const int left = L.plot.x + 8, right = L.plot.br().x - (bw + 8);
    const int top = L.plot.y + 8, bottom = L.plot.br().y - (bh + 8);
    cv::Rect box;
    int least = -1;
    for (const cv::Point corner :
         {cv::Point(right, top), cv::Point(left, top), cv::Point(right, bottom), cv::Point(left, bottom)}) {
      const cv::Rect r = cv::Rect(corner.x, corner.y, bw, bh) & L.plot;
      if (r.area() == 0) continue;
      const int covered = cv::countNonZero(ink(r - L.plot.tl()));
      if (least < 0 || covered < least) least = covered, box = r;
    }
    if (least < 0) box = cv::Rect(right, top, bw, bh) & L.plot;
    cv::rectangle(img, box, kWhite, -1);
    cv::rectangle(img, box, cv::Scalar(160, 160, 160), 1);
    for (size_t k = 0; k < named.size(); ++k) {
      const Series& s = series[named[k]];
      const cv::Scalar c = s.colour[0] < 0 ? palette_colour(static_cast<int>(named[k])) : s.colour;
      const int y = box.y + 4 + static_cast<int>(k) * row_h + row_h / 2;
      double phase = 0;
      draw_segment(img, cv::Point2d(box.x + 6, y), cv::Point2d(box.x + 6 + sample_w, y), c, s.style, phase);
      draw_text(img, fit_text(s.name, lfs, w), {box.x + 12 + sample_w, y + 5}, lfs, kBlack);
    }
  }
  if (layout_out) *layout_out = L;
  return img;
}

void save_line_chart(const std::vector<Series>& series, const LineChartOptions& opt,
                     const std::filesystem::path& png) {
  save_png(render_line_chart(series, opt), png);
}

}  // namespace episodic::viz

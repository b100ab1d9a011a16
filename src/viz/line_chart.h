// episodic/viz/line_chart.h — line charts (training curves, PSNR per frame) as PNG.
//
// Usage:
//   episodic::viz::Series loss{"train loss", steps, losses};
//   episodic::viz::Series val{"validation", vsteps, vlosses};
//   val.band = vstd;                                  // shaded mean ± std
//   episodic::viz::LineChartOptions opt;
//   opt.title = "loss"; opt.x_label = "step"; opt.y_label = "loss"; opt.log_y = true;
//   episodic::viz::save_line_chart({loss, val}, opt, "run/loss.png");
//
// Contract: every series has x.size() == y.size() (band empty or the same
// size); points that are not finite (or not > 0 on a log axis) are skipped
// and break the line. An empty chart (no drawable point) still renders axes.
// Pure OpenCV, no libtorch; thread-safe (no shared state).
#pragma once

#include <opencv2/core.hpp>

#include <filesystem>
#include <string>
#include <vector>

namespace episodic::viz {

enum class LineStyle { kSolid, kDashed };

/// One named curve.
struct Series {
  std::string name;       ///< legend entry; empty = not in the legend
  std::vector<double> x;  ///< x values, any order is drawn as given
  std::vector<double> y;  ///< y values, same size as x
  /// Optional half-width of a shaded band around y (e.g. the std over folds
  /// or clips): the band spans y - band .. y + band. Empty = no band.
  std::vector<double> band;
  LineStyle style = LineStyle::kSolid;
  /// Draw a small circle at every point (useful for few points).
  bool markers = false;
  /// Colour (BGR); negative first component = the palette colour of the
  /// series' position.
  cv::Scalar colour = cv::Scalar(-1, 0, 0);
};

struct LineChartOptions {
  std::string title;             ///< drawn centred above the plot; empty = none
  std::string x_label, y_label;  ///< axis titles
  int width = 800;               ///< image size in pixels
  int height = 500;
  /// Logarithmic y axis (base 10); values <= 0 are skipped.
  bool log_y = false;
  /// Fixed axis ranges; NaN = from the data (with a small margin).
  double x_min = NAN, x_max = NAN, y_min = NAN, y_max = NAN;
  /// Legend (when any series is named) in the corner of the plot that the
  /// lines and markers cross least; the top-right one on a tie.
  bool legend = true;
  /// Opacity of the shaded bands, 0..1.
  double band_alpha = 0.2;
};

/// Where the plot area lies and how data map to pixels (for tests and for
/// callers that annotate a chart).
struct ChartLayout {
  cv::Rect plot;                ///< the plot area in the image
  double x_min = 0, x_max = 1;  ///< data range of the x axis
  double y_min = 0, y_max = 1;  ///< data range of the y axis (log10 values when log_y)
  bool log_y = false;
  /// Pixel position of a data point (x, y in data units, not log).
  cv::Point2d to_pixel(double x, double y) const;
};

/// Renders the chart as an 8-bit BGR image of opt.width × opt.height.
/// Throws episodic::Error for mismatched series sizes or a too small image.
cv::Mat render_line_chart(const std::vector<Series>& series, const LineChartOptions& opt,
                          ChartLayout* layout = nullptr);

/// render_line_chart + save_png (atomic).
void save_line_chart(const std::vector<Series>& series, const LineChartOptions& opt,
                     const std::filesystem::path& png);

/// "Nice" tick positions (1, 2, 5 × 10^k steps) covering [lo, hi], about
/// `target` of them.
std::vector<double> nice_ticks(double lo, double hi, int target = 6);

}  // namespace episodic::viz

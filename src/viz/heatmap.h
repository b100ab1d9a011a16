// episodic/viz/heatmap.h — labelled matrix heatmaps (class × class similarity) as PNG.
//
// Usage:
//   cv::Mat1d sim(n, n);  ...                    // e.g. mean cosine per class pair
//   episodic::viz::HeatmapOptions opt;
//   opt.title = "mean cosine similarity (raw)";
//   episodic::viz::save_heatmap(sim, class_names, class_names, opt, "out/sim.png");
//
// Readability at any size: the cell size is chosen so the matrix is about
// opt.target_px wide (at least opt.min_cell_px per cell). Class names are
// drawn when a cell is tall enough to hold legible text (opt.min_label_px);
// otherwise the axes carry index ticks every few rows ("0", "10", ...) and the
// names are left out — at 174 classes the picture stays a readable matrix.
// Values are written into the cells when the cells are large (few classes).
// NaN cells are drawn grey. Pure OpenCV; thread-safe.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <filesystem>
#include <string>
#include <vector>

namespace episodic::viz {

struct HeatmapOptions {
  std::string title;             ///< drawn above the matrix; empty = none
  std::string x_label, y_label;  ///< axis titles (e.g. "class")
  /// Colour range; NaN = the finite min / max of the matrix.
  double v_min = NAN, v_max = NAN;
  /// OpenCV colourmap (cv::COLORMAP_*); default viridis.
  int colourmap = cv::COLORMAP_VIRIDIS;
  /// Wanted width of the matrix part in pixels; the cell size follows.
  int target_px = 720;
  /// Cell size bounds in pixels.
  int min_cell_px = 3, max_cell_px = 60;
  /// Smallest cell height at which row / column names are drawn.
  int min_label_px = 9;
  /// Longest label in pixels; longer names are shortened with "..".
  int max_label_px = 220;
  /// Write the value into each cell when cells are at least this many
  /// pixels (and the matrix has at most 20 rows). 0 = never.
  int annotate_min_cell_px = 40;
  /// printf format for annotations and colour-bar ticks.
  std::string value_format = "%.2f";
};

/// Where the cells lie (for tests and annotations).
struct HeatmapLayout {
  cv::Rect matrix;  ///< the cells' area
  int cell_px = 0;  ///< side of one cell
  bool labels_drawn = false;
  int tick_step = 1;  ///< when labels are not drawn: index tick spacing
  double v_min = 0, v_max = 1;
  /// Centre pixel of cell (row, col).
  cv::Point cell_center(int row, int col) const;
};

/// values: rows × cols, CV_64F or CV_32F (one channel). row_labels /
/// col_labels: empty or of size rows / cols. Returns an 8-bit BGR image.
/// Throws episodic::Error for an empty matrix or label counts that do not
/// match.
cv::Mat render_heatmap(const cv::Mat& values, const std::vector<std::string>& row_labels,
                       const std::vector<std::string>& col_labels, const HeatmapOptions& opt,
                       HeatmapLayout* layout = nullptr);

/// render_heatmap + save_png (atomic).
void save_heatmap(const cv::Mat& values, const std::vector<std::string>& row_labels,
                  const std::vector<std::string>& col_labels, const HeatmapOptions& opt,
                  const std::filesystem::path& png);

/// The colour (BGR) a value maps to under `colourmap` on [v_min, v_max].
cv::Vec3b heatmap_colour(double v, double v_min, double v_max, int colourmap);

}  // namespace episodic::viz

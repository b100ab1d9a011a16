// episodic/viz/image_grid.h — rows of frames with row and column captions, as PNG.
//
// Usage:
//   std::vector<std::vector<cv::Mat>> rows = {truth_frames, model_frames};
//   episodic::viz::GridOptions opt;
//   opt.row_captions = {"ground truth", "reconstruction + prediction"};
//   opt.col_captions = {"t1", "t2", ...};
//   episodic::viz::save_image_grid(rows, opt, "out/examples.png");
//   cv::Mat f = episodic::viz::rgb_to_mat(clip.frame(0), clip.height, clip.width);
//
// Images are 8-bit BGR (1 or 3 channels; grey is expanded). Every cell has
// the same size: opt.cell_width × opt.cell_height, or the first image's size
// when those are 0; images of another size are resized (aspect kept,
// centred). With fit_column_widths each column is as wide as its widest image
// at the cell height instead (panels of different aspect side by side). Rows
// may have different lengths (nothing is drawn past a short row's end); an
// empty image is a grey cell. Row captions may hold several lines ('\n').
// Every picture sheet of the project (recall, dataset preview, PSNR
// examples, act) is drawn here. Pure OpenCV; thread-safe.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace episodic::viz {

struct GridOptions {
  std::string title;                      ///< above the grid; empty = none
  std::vector<std::string> row_captions;  ///< left of each row; empty = none
  std::vector<std::string> col_captions;  ///< above each column (smaller, then cut, when long); empty = none
  int cell_width = 0, cell_height = 0;    ///< 0 = the first image's size
  /// Smallest cell side: tiny frames (e.g. 16×16) are scaled up with
  /// nearest-neighbour so they remain visible.
  int min_cell_px = 64;
  int gap = 4;  ///< pixels between cells
  /// Pixels around the cells; -1 = the original frame: gap on the left and
  /// top, two gaps on the right and bottom.
  int margin = -1;
  int col_caption_height = 24;  ///< the band of the column captions
  /// Draw a vertical separator before this column (e.g. between the
  /// reconstructed and the predicted frames); -1 = none.
  int separator_before_col = -1;
  /// Horizontal rules above these rows (e.g. where the class changes).
  std::vector<int> rule_before_rows;
  /// The widest the row captions may be, in pixels (longer lines are cut).
  int max_caption_px = 260;
  /// Each column as wide as its widest image scaled to the cell height
  /// (aspect kept) instead of one cell width for all.
  bool fit_column_widths = false;
};

/// Where the cells lie (for tests).
struct GridLayout {
  int cell_width = 0, cell_height = 0;  ///< cell_width: of column 0 with fit_column_widths
  /// The rectangle of cell (row, col).
  std::vector<std::vector<cv::Rect>> cells;
};

/// Throws episodic::Error when there is no image at all or an image has an
/// unsupported type.
cv::Mat render_image_grid(const std::vector<std::vector<cv::Mat>>& rows, const GridOptions& opt,
                          GridLayout* layout = nullptr);

/// render_image_grid + save_png (atomic).
void save_image_grid(const std::vector<std::vector<cv::Mat>>& rows, const GridOptions& opt,
                     const std::filesystem::path& png);

/// Copies an RGB frame (H*W*3 bytes, the Clip layout) into a BGR cv::Mat.
cv::Mat rgb_to_mat(const uint8_t* rgb, int height, int width);

/// Converts a float frame [H, W, 3] RGB in [0,1] (clipped) into a BGR cv::Mat.
cv::Mat rgb_float_to_mat(const float* rgb, int height, int width);

}  // namespace episodic::viz

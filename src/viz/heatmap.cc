#include "viz/heatmap.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "util/error.h"
#include "util/strings.h"
#include "viz/draw_util.h"

namespace episodic::viz {

cv::Point HeatmapLayout::cell_center(int row, int col) const {
  return {matrix.x + col * cell_px + cell_px / 2, matrix.y + row * cell_px + cell_px / 2};
}

cv::Vec3b heatmap_colour(double v, double v_min, double v_max, int colourmap) {
  if (!std::isfinite(v)) return {160, 160, 160};
  double f = v_max > v_min ? (v - v_min) / (v_max - v_min) : 0.5;
  f = std::clamp(f, 0.0, 1.0);
  cv::Mat1b g(1, 1, static_cast<uchar>(cvRound(f * 255.0)));
  cv::Mat c;
  cv::applyColorMap(g, c, colourmap);
  return c.at<cv::Vec3b>(0, 0);
}

namespace {}  // namespace

cv::Mat render_heatmap(const cv::Mat& values_in, const std::vector<std::string>& row_labels,
                       const std::vector<std::string>& col_labels, const HeatmapOptions& opt,
                       HeatmapLayout* layout_out) {
  if (values_in.empty() || values_in.channels() != 1)
    throw Error("heatmap '" + opt.title + "': expected a non-empty one-channel matrix");
  cv::Mat1d values;
  values_in.convertTo(values, CV_64F);
  const int rows = values.rows, cols = values.cols;
  if (!row_labels.empty() && static_cast<int>(row_labels.size()) != rows)
    throw Error("heatmap '" + opt.title + "': " + std::to_string(row_labels.size()) + " row labels for " +
                std::to_string(rows) + " rows");
  if (!col_labels.empty() && static_cast<int>(col_labels.size()) != cols)
    throw Error("heatmap '" + opt.title + "': " + std::to_string(col_labels.size()) + " column labels for " +
                std::to_string(cols) + " columns");

  HeatmapLayout L;
  L.v_min = opt.v_min, L.v_max = opt.v_max;
  if (!std::isfinite(L.v_min) || !std::isfinite(L.v_max)) {
    double lo = INFINITY, hi = -INFINITY;
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c)
        if (std::isfinite(values(r, c))) lo = std::min(lo, values(r, c)), hi = std::max(hi, values(r, c));
    if (!std::isfinite(lo)) lo = 0, hi = 1;
    if (!std::isfinite(opt.v_min)) L.v_min = lo;
    if (!std::isfinite(opt.v_max)) L.v_max = hi;
  }
  if (L.v_max <= L.v_min) L.v_max = L.v_min + 1e-9;

  const int n = std::max(rows, cols);
  L.cell_px = std::clamp(opt.target_px / n, opt.min_cell_px, opt.max_cell_px);
  const bool has_labels = !row_labels.empty() || !col_labels.empty();
  L.labels_drawn = has_labels && L.cell_px >= opt.min_label_px;
  const double label_fs = std::min(0.5, font_scale_for_height(std::min(L.cell_px - 1, 16)));

  // Index ticks when names are not drawn: a step of 1, 2, 5, 10, 20, 50 ...
  // so that ticks are at least ~25 px apart.
  if (!L.labels_drawn) {
    int step = 1;
    for (int m = 1; step * L.cell_px < 25; m *= 10) {
      for (int s : {1, 2, 5}) {
        step = s * m;
        if (step * L.cell_px >= 25) break;
      }
    }
    L.tick_step = step;
  }
  const double tick_fs = 0.4;

  auto label_text = [&](const std::vector<std::string>& labels, int i) {
    return fit_text(labels.empty() ? std::to_string(i) : labels[i], label_fs, opt.max_label_px);
  };
  int row_label_w = 0, col_label_h = 0;
  if (L.labels_drawn) {
    for (int r = 0; r < rows; ++r)
      row_label_w = std::max(row_label_w, text_size(label_text(row_labels, r), label_fs).width);
    for (int c = 0; c < cols; ++c)
      col_label_h = std::max(col_label_h, text_size(label_text(col_labels, c), label_fs).width);
  } else {
    row_label_w = text_size(std::to_string(rows - 1), tick_fs).width;
    col_label_h = text_size(std::to_string(cols - 1), tick_fs).height;
  }

  const int title_h = opt.title.empty() ? 8 : 36;
  const int axis_title = 22;
  const int left = 8 + (opt.y_label.empty() ? 0 : axis_title) + row_label_w + 10;
  const int top = title_h + (opt.x_label.empty() ? 0 : axis_title) + col_label_h + 10;
  const int mw = cols * L.cell_px, mh = rows * L.cell_px;
  const int bar_w = 18, bar_gap = 16;
  const std::string lo_t = format(opt.value_format.c_str(), L.v_min),
                    hi_t = format(opt.value_format.c_str(), L.v_max);
  const int bar_label_w = std::max(text_size(lo_t, tick_fs).width, text_size(hi_t, tick_fs).width);
  const int width = left + mw + bar_gap + bar_w + 8 + bar_label_w + 12;
  const int height = top + std::max(mh, 100) + 12;
  L.matrix = cv::Rect(left, top, mw, mh);

  cv::Mat img(height, width, CV_8UC3, kWhite);

  // Cells.
  cv::Mat1b idx(rows, cols);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      double f = (values(r, c) - L.v_min) / (L.v_max - L.v_min);
      idx(r, c) = static_cast<uchar>(cvRound(std::clamp(f, 0.0, 1.0) * 255.0));
    }
  cv::Mat coloured;
  cv::applyColorMap(idx, coloured, opt.colourmap);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c)
      if (!std::isfinite(values(r, c))) coloured.at<cv::Vec3b>(r, c) = {160, 160, 160};
  cv::Mat big;
  cv::resize(coloured, big, {mw, mh}, 0, 0, cv::INTER_NEAREST);
  big.copyTo(img(L.matrix));
  if (L.cell_px >= 12) {  // thin separators help reading large cells
    for (int k = 1; k < rows; ++k)
      cv::line(img, {left, top + k * L.cell_px}, {left + mw - 1, top + k * L.cell_px}, kWhite, 1);
    for (int k = 1; k < cols; ++k)
      cv::line(img, {left + k * L.cell_px, top}, {left + k * L.cell_px, top + mh - 1}, kWhite, 1);
  }
  cv::rectangle(img, L.matrix, kBlack, 1);

  // Values in cells.
  if (opt.annotate_min_cell_px > 0 && L.cell_px >= opt.annotate_min_cell_px && rows <= 20 && cols <= 20) {
    const double afs = std::min(0.45, font_scale_for_height(L.cell_px * 0.45));
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) {
        if (!std::isfinite(values(r, c))) continue;
        const cv::Vec3b bg = coloured.at<cv::Vec3b>(r, c);
        const double lum = 0.114 * bg[0] + 0.587 * bg[1] + 0.299 * bg[2];
        const std::string t = fit_text(format(opt.value_format.c_str(), values(r, c)), afs, L.cell_px - 2);
        const cv::Size ts = text_size(t, afs);
        const cv::Point ctr = L.cell_center(r, c);
        draw_text(img, t, {ctr.x - ts.width / 2, ctr.y + ts.height / 2 - 3}, afs,
                  lum > 128 ? kBlack : kWhite);
      }
  }

  // Row / column labels or index ticks.
  if (L.labels_drawn) {
    for (int r = 0; r < rows; ++r) {
      const std::string t = label_text(row_labels, r);
      const cv::Size ts = text_size(t, label_fs);
      draw_text(img, t, {left - 6 - ts.width, L.cell_center(r, 0).y + ts.height / 2 - 2}, label_fs, kBlack);
    }
    for (int c = 0; c < cols; ++c) {
      const std::string t = label_text(col_labels, c);
      const cv::Size ts = text_size(t, label_fs);
      draw_text_vertical(img, t, {L.cell_center(0, c).x - ts.height / 2, top - 6 - ts.width}, label_fs,
                         kBlack);
    }
  } else {
    for (int r = 0; r < rows; r += L.tick_step) {
      const int y = L.cell_center(r, 0).y;
      cv::line(img, {left - 4, y}, {left - 1, y}, kBlack, 1);
      const std::string t = std::to_string(r);
      const cv::Size ts = text_size(t, tick_fs);
      draw_text(img, t, {left - 6 - ts.width, y + ts.height / 2 - 2}, tick_fs, kBlack);
    }
    for (int c = 0; c < cols; c += L.tick_step) {
      const int x = L.cell_center(0, c).x;
      cv::line(img, {x, top - 4}, {x, top - 1}, kBlack, 1);
      const std::string t = std::to_string(c);
      const cv::Size ts = text_size(t, tick_fs);
      draw_text(img, t, {x - ts.width / 2, top - 7}, tick_fs, kBlack);
    }
  }

  // Axis titles and title.
  if (!opt.x_label.empty()) {
    const double fs = 0.5;
    const cv::Size ts = text_size(opt.x_label, fs);
    draw_text(img, opt.x_label, {left + (mw - ts.width) / 2, title_h + 16}, fs, kBlack);
  }
  if (!opt.y_label.empty()) {
    const double fs = 0.5;
    const cv::Size ts = text_size(opt.y_label, fs);
    draw_text_vertical(img, opt.y_label, {6, top + (mh - ts.width) / 2}, fs, kBlack);
  }
  if (!opt.title.empty()) {
    const double fs = 0.6;
    const std::string t = fit_text(opt.title, fs, width - 16);
    const cv::Size ts = text_size(t, fs, 2);
    draw_text(img, t, {(width - ts.width) / 2, 25}, fs, kBlack, 2);
  }

  // Colour bar: v_max at the top, v_min at the bottom.
  const int bar_h = std::max(mh, 100);
  const cv::Rect bar(left + mw + bar_gap, top, bar_w, bar_h);
  for (int y = 0; y < bar.height; ++y) {
    const double v = L.v_max - (L.v_max - L.v_min) * y / std::max(1, bar.height - 1);
    const cv::Vec3b c = heatmap_colour(v, L.v_min, L.v_max, opt.colourmap);
    cv::line(img, {bar.x, bar.y + y}, {bar.x + bar.width - 1, bar.y + y}, cv::Scalar(c[0], c[1], c[2]), 1);
  }
  cv::rectangle(img, bar, kBlack, 1);
  draw_text(img, hi_t, {bar.br().x + 6, bar.y + 10}, tick_fs, kBlack);
  draw_text(img, lo_t, {bar.br().x + 6, bar.br().y}, tick_fs, kBlack);

  if (layout_out) *layout_out = L;
  return img;
}

void save_heatmap(const cv::Mat& values, const std::vector<std::string>& row_labels,
                  const std::vector<std::string>& col_labels, const HeatmapOptions& opt,
                  const std::filesystem::path& png) {
  save_png(render_heatmap(values, row_labels, col_labels, opt), png);
}

}  // namespace episodic::viz

#include "viz/image_grid.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

#include "util/error.h"
#include "viz/draw_util.h"

namespace episodic::viz {

cv::Mat rgb_to_mat(const uint8_t* rgb, int height, int width) {
  cv::Mat wrap(height, width, CV_8UC3, const_cast<uint8_t*>(rgb));
  cv::Mat bgr;
  cv::cvtColor(wrap, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

cv::Mat rgb_float_to_mat(const float* rgb, int height, int width) {
  cv::Mat out(height, width, CV_8UC3);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const float* p = rgb + (static_cast<size_t>(y) * width + x) * 3;
      cv::Vec3b& o = out.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) {
        const float v = std::clamp(p[c], 0.0f, 1.0f);
        o[2 - c] = static_cast<uint8_t>(std::lround(v * 255.0f));
      }
    }
  return out;
}

namespace {
cv::Mat to_bgr8(const cv::Mat& m, const std::string& where) {
  if (m.depth() != CV_8U)
    throw Error("image grid: " + where + " is not an 8-bit image (depth " +
                std::to_string(m.depth()) + ")");
  if (m.channels() == 3) return m;
  cv::Mat out;
  if (m.channels() == 1) cv::cvtColor(m, out, cv::COLOR_GRAY2BGR);
  else if (m.channels() == 4) cv::cvtColor(m, out, cv::COLOR_BGRA2BGR);
  else throw Error("image grid: " + where + " has " + std::to_string(m.channels()) +
                   " channels, expected 1, 3 or 4");
  return out;
}
}  // namespace

cv::Mat render_image_grid(const std::vector<std::vector<cv::Mat>>& rows, const GridOptions& opt,
                          GridLayout* layout_out) {
  int cw = opt.cell_width, ch = opt.cell_height;
  size_t ncols = 0;
  for (const auto& r : rows) {
    ncols = std::max(ncols, r.size());
    for (const auto& m : r)
      if (!m.empty() && (cw == 0 || ch == 0)) {
        if (cw == 0) cw = m.cols;
        if (ch == 0) ch = m.rows;
      }
  }
  if (cw == 0 || ch == 0) throw Error("image grid '" + opt.title + "': no image to draw");
  ncols = std::max(ncols, opt.col_captions.size());
  if (std::min(cw, ch) < opt.min_cell_px) {
    const double s = static_cast<double>(opt.min_cell_px) / std::min(cw, ch);
    cw = static_cast<int>(std::lround(cw * s));
    ch = static_cast<int>(std::lround(ch * s));
  }
  const size_t nrows = std::max(rows.size(), opt.row_captions.size());
  const double fs = 0.45;
  int cap_w = 0;
  for (const auto& c : opt.row_captions) cap_w = std::max(cap_w, text_size(c, fs).width);
  cap_w = std::min(cap_w, 260);
  const int left = opt.row_captions.empty() ? opt.gap : cap_w + 14;
  const int title_h = opt.title.empty() ? 0 : 32;
  const int top = title_h + (opt.col_captions.empty() ? opt.gap : 24);
  const int sep_extra = opt.separator_before_col > 0 ? 8 : 0;
  const int width = left + static_cast<int>(ncols) * (cw + opt.gap) + sep_extra + opt.gap;
  const int height = top + static_cast<int>(nrows) * (ch + opt.gap) + opt.gap;

  cv::Mat img(height, width, CV_8UC3, kWhite);
  GridLayout L;
  L.cell_width = cw, L.cell_height = ch;
  L.cells.resize(nrows);
  auto col_x = [&](size_t c) {
    int x = left + static_cast<int>(c) * (cw + opt.gap);
    if (opt.separator_before_col > 0 && static_cast<int>(c) >= opt.separator_before_col) x += sep_extra;
    return x;
  };
  for (size_t r = 0; r < nrows; ++r) {
    const int y = top + static_cast<int>(r) * (ch + opt.gap);
    for (size_t c = 0; c < ncols; ++c) {
      const cv::Rect cell(col_x(c), y, cw, ch);
      L.cells[r].push_back(cell);
      cv::rectangle(img, cell, cv::Scalar(240, 240, 240), -1);
      if (r >= rows.size() || c >= rows[r].size() || rows[r][c].empty()) continue;
      cv::Mat m = to_bgr8(rows[r][c], "row " + std::to_string(r) + " column " + std::to_string(c));
      const double s = std::min(static_cast<double>(cw) / m.cols, static_cast<double>(ch) / m.rows);
      const int w = std::max(1, static_cast<int>(std::lround(m.cols * s)));
      const int h = std::max(1, static_cast<int>(std::lround(m.rows * s)));
      cv::Mat scaled;
      cv::resize(m, scaled, {w, h}, 0, 0, s >= 1.0 ? cv::INTER_NEAREST : cv::INTER_AREA);
      scaled.copyTo(img(cv::Rect(cell.x + (cw - w) / 2, cell.y + (ch - h) / 2, w, h)));
    }
    if (r < opt.row_captions.size()) {
      const std::string t = fit_text(opt.row_captions[r], fs, cap_w);
      const cv::Size ts = text_size(t, fs);
      draw_text(img, t, {left - 8 - ts.width, y + ch / 2 + ts.height / 2 - 3}, fs, kBlack);
    }
  }
  for (size_t c = 0; c < opt.col_captions.size(); ++c) {
    const std::string t = fit_text(opt.col_captions[c], fs, cw + opt.gap);
    const cv::Size ts = text_size(t, fs);
    draw_text(img, t, {col_x(c) + (cw - ts.width) / 2, top - 8}, fs, kBlack);
  }
  if (opt.separator_before_col > 0 && static_cast<size_t>(opt.separator_before_col) < ncols) {
    const int x = col_x(opt.separator_before_col) - (opt.gap + sep_extra) / 2 - 1;
    cv::line(img, {x, top - 4}, {x, height - opt.gap}, cv::Scalar(80, 80, 80), 2);
  }
  if (!opt.title.empty()) {
    const double tfs = 0.6;
    const std::string t = fit_text(opt.title, tfs, width - 12);
    const cv::Size ts = text_size(t, tfs, 2);
    draw_text(img, t, {(width - ts.width) / 2, 24}, tfs, kBlack, 2);
  }
  if (layout_out) *layout_out = L;
  return img;
}

void save_image_grid(const std::vector<std::vector<cv::Mat>>& rows, const GridOptions& opt,
                     const std::filesystem::path& png) {
  save_png(render_image_grid(rows, opt), png);
}

}  // namespace episodic::viz

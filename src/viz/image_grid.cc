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
    throw Error("image grid: " + where + " is not an 8-bit image (depth " + std::to_string(m.depth()) + ")");
  if (m.channels() == 3) return m;
  cv::Mat out;
  if (m.channels() == 1) cv::cvtColor(m, out, cv::COLOR_GRAY2BGR);
  else if (m.channels() == 4) cv::cvtColor(m, out, cv::COLOR_BGRA2BGR);
  else
    throw Error("image grid: " + where + " has " + std::to_string(m.channels()) +
                " channels, expected 1, 3 or 4");
  return out;
}

std::vector<std::string> caption_lines(const std::string& caption) {
  std::vector<std::string> lines;
  size_t from = 0;
  for (size_t p; (p = caption.find('\n', from)) != std::string::npos; from = p + 1)
    lines.push_back(caption.substr(from, p - from));
  lines.push_back(caption.substr(from));
  return lines;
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
  // Column widths: one cell width, or the widest image of each column at
  // the cell height.
  std::vector<int> col_w(ncols, cw);
  if (opt.fit_column_widths) {
    for (size_t c = 0; c < ncols; ++c) {
      int w = 0;
      for (const auto& r : rows)
        if (c < r.size() && !r[c].empty())
          w = std::max(w, static_cast<int>(std::lround(static_cast<double>(r[c].cols) * ch / r[c].rows)));
      col_w[c] = std::max(1, w > 0 ? w : cw);
    }
  }
  const size_t nrows = std::max(rows.size(), opt.row_captions.size());
  const double fs = 0.45;
  const int line_h = 17;
  int cap_w = 0, cap_lines = 1;
  for (const auto& c : opt.row_captions) {
    const auto lines = caption_lines(c);
    cap_lines = std::max(cap_lines, static_cast<int>(lines.size()));
    for (const auto& l : lines) cap_w = std::max(cap_w, text_size(l, fs).width);
  }
  cap_w = std::min(cap_w, opt.max_caption_px);
  // A row is as high as its cells, or as its caption's lines where more.
  const int row_h = std::max(ch, opt.row_captions.empty() ? 0 : cap_lines * line_h);
  const int outer = opt.margin >= 0 ? opt.margin : opt.gap;
  const int left = opt.row_captions.empty() ? outer : cap_w + 14;
  const int title_h = opt.title.empty() ? 0 : 32;
  const int top = title_h + (opt.col_captions.empty() ? outer : opt.col_caption_height);
  const int sep_extra = opt.separator_before_col > 0 ? 8 : 0;
  std::vector<int> col_x(ncols + 1, left);
  for (size_t c = 0; c < ncols; ++c) {
    if (opt.separator_before_col > 0 && static_cast<int>(c) == opt.separator_before_col)
      col_x[c] += sep_extra;
    col_x[c + 1] = col_x[c] + col_w[c] + opt.gap;
  }
  if (opt.separator_before_col > 0 && static_cast<size_t>(opt.separator_before_col) >= ncols)
    col_x[ncols] += sep_extra;
  const int end_pad = opt.margin >= 0 ? opt.margin - opt.gap : opt.gap;  // after the last gap
  const int width = col_x[ncols] + end_pad;
  const int height = top + static_cast<int>(nrows) * (row_h + opt.gap) + end_pad;

  cv::Mat img(height, width, CV_8UC3, kWhite);
  GridLayout L;
  L.cell_width = col_w.empty() ? cw : col_w[0], L.cell_height = ch;
  L.cells.resize(nrows);
  for (size_t r = 0; r < nrows; ++r) {
    const int y = top + static_cast<int>(r) * (row_h + opt.gap);
    const int cell_y = y + (row_h - ch) / 2;
    for (size_t c = 0; c < ncols; ++c) {
      const cv::Rect cell(col_x[c], cell_y, col_w[c], ch);
      L.cells[r].push_back(cell);
      if (r >= rows.size() || c >= rows[r].size()) continue;  // past a short row: nothing drawn
      cv::rectangle(img, cell, cv::Scalar(240, 240, 240), -1);
      if (rows[r][c].empty()) continue;
      cv::Mat m = to_bgr8(rows[r][c], "row " + std::to_string(r) + " column " + std::to_string(c));
      const double s = std::min(static_cast<double>(cell.width) / m.cols, static_cast<double>(ch) / m.rows);
      const int w = std::max(1, static_cast<int>(std::lround(m.cols * s)));
      const int h = std::max(1, static_cast<int>(std::lround(m.rows * s)));
      cv::Mat scaled;
      if (w == m.cols && h == m.rows) scaled = m;
      else cv::resize(m, scaled, {w, h}, 0, 0, s >= 1.0 ? cv::INTER_NEAREST : cv::INTER_AREA);
      scaled.copyTo(img(cv::Rect(cell.x + (cell.width - w) / 2, cell.y + (ch - h) / 2, w, h)));
    }
    if (r < opt.row_captions.size()) {
      const auto lines = caption_lines(opt.row_captions[r]);
      // Lines centred on the row, line_h apart.
      int mid = y + row_h / 2 - (static_cast<int>(lines.size()) - 1) * line_h / 2;
      for (const auto& line : lines) {
        const std::string t = fit_text(line, fs, cap_w);
        const cv::Size ts = text_size(t, fs);
        draw_text(img, t, {left - 8 - ts.width, mid + ts.height / 2 - 3}, fs, kBlack);
        mid += line_h;
      }
    }
  }
  for (int r : opt.rule_before_rows) {
    if (r <= 0 || static_cast<size_t>(r) >= nrows) continue;
    const int y = top + r * (row_h + opt.gap) - (opt.gap + 1) / 2;
    cv::line(img, {0, y}, {width - 1, y}, cv::Scalar(120, 120, 120), 1);
  }
  for (size_t c = 0; c < opt.col_captions.size(); ++c) {
    // A long caption is drawn smaller (down to about half the size) before it is cut.
    const int room = col_w[c] + opt.gap;
    double cfs = fs;
    while (cfs > fs * 0.55 && text_size(opt.col_captions[c], cfs).width > room) cfs -= 0.025;
    const std::string t = fit_text(opt.col_captions[c], cfs, room);
    const cv::Size ts = text_size(t, cfs);
    draw_text(img, t, {col_x[c] + (col_w[c] - ts.width) / 2, top - 8}, cfs, kBlack);
  }
  if (opt.separator_before_col > 0 && static_cast<size_t>(opt.separator_before_col) < ncols) {
    const int x = col_x[opt.separator_before_col] - (opt.gap + sep_extra) / 2 - 1;
    cv::line(img, {x, top - 4}, {x, height - outer}, cv::Scalar(80, 80, 80), 2);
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

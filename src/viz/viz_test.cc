// Tests of the viz component: files are written, sizes follow the options,
// and pixels land where the layout says.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <filesystem>

#include "util/error.h"
#include "util/file_util.h"
#include "viz/draw_util.h"
#include "viz/heatmap.h"
#include "viz/html_report.h"
#include "viz/image_grid.h"
#include "viz/line_chart.h"
#include "viz/table.h"
#include "testing/temp_dir.h"

namespace fs = std::filesystem;
using namespace episodic::viz;

namespace {

using episodic::testing::temp_dir;

int colour_distance(const cv::Vec3b& a, const cv::Scalar& b) {
  return std::abs(a[0] - static_cast<int>(b[0])) + std::abs(a[1] - static_cast<int>(b[1])) +
         std::abs(a[2] - static_cast<int>(b[2]));
}

// Smallest colour distance to `c` in a (2r+1)² window around p.
int nearest_distance(const cv::Mat& img, cv::Point2d p, const cv::Scalar& c, int r = 2) {
  int best = 1 << 20;
  for (int dy = -r; dy <= r; ++dy)
    for (int dx = -r; dx <= r; ++dx) {
      const int x = static_cast<int>(std::lround(p.x)) + dx, y = static_cast<int>(std::lround(p.y)) + dy;
      if (x < 0 || y < 0 || x >= img.cols || y >= img.rows) continue;
      best = std::min(best, colour_distance(img.at<cv::Vec3b>(y, x), c));
    }
  return best;
}

}  // namespace

TEST(NiceTicks, CoverRangeWithRoundSteps) {
  auto t = nice_ticks(0.0, 1.0, 5);
  ASSERT_GE(t.size(), 3u);
  EXPECT_DOUBLE_EQ(t.front(), 0.0);
  EXPECT_NEAR(t.back(), 1.0, 1e-12);
  const double step = t[1] - t[0];
  EXPECT_TRUE(std::fabs(step - 0.2) < 1e-12 || std::fabs(step - 0.25) < 1e-12 ||
              std::fabs(step - 0.1) < 1e-12 || std::fabs(step - 0.5) < 1e-12);
  auto u = nice_ticks(13.0, 97.0, 6);
  for (double v : u) {
    EXPECT_GE(v, 13.0);
    EXPECT_LE(v, 97.0);
    EXPECT_NEAR(std::fmod(v, 10.0), 0.0, 1e-9);  // step 10 or 20
  }
  EXPECT_TRUE(nice_ticks(1.0, 1.0).empty());
}

TEST(LineChart, WritesPngOfRequestedSizeWithCurvesAtTheirPoints) {
  const fs::path dir = temp_dir("chart");
  Series a{"model", {1, 2, 3, 4, 5}, {30, 29, 28, 26, 24}};
  a.band = {1, 1, 1.5, 2, 2};
  a.markers = true;
  Series b{"baseline", {1, 2, 3, 4, 5}, {15, 15, 15, 15, 15}};
  b.style = LineStyle::kDashed;
  LineChartOptions opt;
  opt.title = "PSNR per frame";
  opt.x_label = "frame";
  opt.y_label = "PSNR (dB)";
  opt.width = 640;
  opt.height = 400;
  ChartLayout L;
  cv::Mat img = render_line_chart({a, b}, opt, &L);
  ASSERT_EQ(img.cols, 640);
  ASSERT_EQ(img.rows, 400);
  ASSERT_EQ(img.type(), CV_8UC3);
  // Each point of series a has its colour (marker) at its mapped position.
  for (size_t i = 0; i < a.x.size(); ++i)
    EXPECT_LT(nearest_distance(img, L.to_pixel(a.x[i], a.y[i]), palette_colour(0)), 40) << i;
  // The solid baseline's colour lies on its line at the first point.
  EXPECT_LT(nearest_distance(img, L.to_pixel(1.0, 15.0), palette_colour(1)), 60);
  // The band is shaded: a pixel between y and y+band is neither white nor the line colour.
  const cv::Point2d inband = L.to_pixel(3.0, 28.0 + 1.0);
  const cv::Vec3b bp = img.at<cv::Vec3b>(static_cast<int>(inband.y), static_cast<int>(inband.x + 10));
  EXPECT_GT(colour_distance(bp, kWhite), 20);
  EXPECT_GT(colour_distance(bp, palette_colour(0)), 100);
  // Far from any curve inside the plot: white background or grid.
  const cv::Point2d empty = L.to_pixel(4.5, 20.0);
  const cv::Vec3b ep = img.at<cv::Vec3b>(static_cast<int>(empty.y), static_cast<int>(empty.x) + 3);
  EXPECT_LT(colour_distance(ep, kWhite), 100);
  // Axis range covers every point and band.
  EXPECT_LE(L.y_min, 15.0);
  EXPECT_GE(L.y_max, 31.0);  // 30 + band 1

  save_line_chart({a, b}, opt, dir / "sub" / "chart.png");
  cv::Mat back = cv::imread((dir / "sub" / "chart.png").string());
  ASSERT_FALSE(back.empty());
  EXPECT_EQ(back.cols, 640);
  EXPECT_EQ(cv::norm(back, img, cv::NORM_INF), 0.0);
  fs::remove_all(dir);
}

TEST(LineChart, LegendGoesToTheCornerTheLinesLeaveFree) {
  // A line rising from the bottom-left to the top-right corner: the legend
  // leaves the top-right corner (its default) for the free top-left one.
  Series up{"rising", {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10}, {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10}};
  up.markers = true;
  LineChartOptions opt;
  opt.x_min = opt.y_min = 0;
  opt.x_max = opt.y_max = 10;
  ChartLayout L;
  const cv::Mat img = render_line_chart({up}, opt, &L);
  const cv::Vec3b border(160, 160, 160);
  auto has_border = [&](const cv::Rect& r) {
    for (int y = r.y; y < r.br().y; ++y)
      for (int x = r.x; x < r.br().x; ++x)
        if (img.at<cv::Vec3b>(y, x) == border) return true;
    return false;
  };
  const cv::Rect top_left(L.plot.x, L.plot.y, L.plot.width / 2, L.plot.height / 2);
  const cv::Rect top_right(L.plot.x + L.plot.width / 2, L.plot.y, L.plot.width / 2, L.plot.height / 2);
  EXPECT_TRUE(has_border(top_left));
  EXPECT_FALSE(has_border(top_right));
  // The line is drawn whole: its top-right marker is not under a legend.
  EXPECT_LT(nearest_distance(img, L.to_pixel(9.0, 9.0), palette_colour(0)), 5);
}

TEST(LineChart, LogYMapsDecadesEvenlyAndSkipsNonPositive) {
  Series s{"loss", {0, 1, 2, 3}, {1.0, 0.1, 0.01, 0.0}};
  LineChartOptions opt;
  opt.log_y = true;
  ChartLayout L;
  cv::Mat img = render_line_chart({s}, opt, &L);
  ASSERT_FALSE(img.empty());
  EXPECT_TRUE(L.log_y);
  const double y1 = L.to_pixel(0, 1.0).y, y2 = L.to_pixel(1, 0.1).y, y3 = L.to_pixel(2, 0.01).y;
  EXPECT_NEAR(y2 - y1, y3 - y2, 1e-6);
  EXPECT_GT(y3, y1);         // smaller values lower on the image
  EXPECT_LE(L.y_min, -2.0);  // log10(0.01), the zero is skipped
}

TEST(LineChart, RejectsMismatchedSeries) {
  Series s{"bad", {1, 2, 3}, {1, 2}};
  EXPECT_THROW(render_line_chart({s}, {}), episodic::Error);
  Series t{"band", {1, 2}, {1, 2}};
  t.band = {1};
  EXPECT_THROW(render_line_chart({t}, {}), episodic::Error);
  LineChartOptions tiny;
  tiny.width = 50;
  EXPECT_THROW(render_line_chart({}, tiny), episodic::Error);
}

TEST(Heatmap, IdentityCellsHaveColormapEnds) {
  const int n = 12;
  cv::Mat1d m = cv::Mat1d::eye(n, n);
  std::vector<std::string> labels;
  for (int i = 0; i < n; ++i) labels.push_back("class " + std::to_string(i));
  HeatmapOptions opt;
  opt.title = "identity";
  HeatmapLayout L;
  cv::Mat img = render_heatmap(m, labels, labels, opt, &L);
  ASSERT_FALSE(img.empty());
  EXPECT_TRUE(L.labels_drawn);
  EXPECT_GE(L.cell_px, 40);  // 12 classes: large, annotated cells
  const cv::Vec3b hi = heatmap_colour(1.0, 0.0, 1.0, opt.colourmap);
  const cv::Vec3b lo = heatmap_colour(0.0, 0.0, 1.0, opt.colourmap);
  ASSERT_GT(cv::norm(hi, lo, cv::NORM_L1), 100);
  // Sample a corner of each cell (away from the annotation text in the middle).
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < n; ++c) {
      const cv::Point p = L.cell_center(r, c) + cv::Point(-L.cell_px / 2 + 3, -L.cell_px / 2 + 3);
      const cv::Vec3b got = img.at<cv::Vec3b>(p);
      EXPECT_EQ(got, r == c ? hi : lo) << r << "," << c;
    }
  // Labels are drawn left of the matrix: some dark pixels there.
  cv::Mat left = img(cv::Rect(0, L.matrix.y, L.matrix.x - 2, L.matrix.height));
  cv::Mat gray;
  cv::cvtColor(left, gray, cv::COLOR_BGR2GRAY);
  EXPECT_GT(cv::countNonZero(gray < 100), 50);
}

TEST(Heatmap, ManyClassesKeepsTicksAndStaysReadableSize) {
  const int n = 174;
  cv::Mat1d m(n, n);
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < n; ++c) m(r, c) = r == c ? 1.0 : 0.1 * ((r + c) % 5);
  std::vector<std::string> labels;
  for (int i = 0; i < n; ++i) labels.push_back("Putting something on something " + std::to_string(i));
  HeatmapOptions opt;
  HeatmapLayout L;
  cv::Mat img = render_heatmap(m, labels, labels, opt, &L);
  EXPECT_FALSE(L.labels_drawn);
  EXPECT_GT(L.tick_step, 1);
  EXPECT_GE(L.cell_px, opt.min_cell_px);
  EXPECT_EQ(L.matrix.width, n * L.cell_px);
  EXPECT_LT(img.cols, 1200);
  EXPECT_EQ(img.at<cv::Vec3b>(L.cell_center(100, 100)), heatmap_colour(1.0, 0.0, 1.0, opt.colourmap));
  // Fixed range: values outside are clamped, NaN is grey.
  m(0, 1) = NAN;
  opt.v_min = 0.0;
  opt.v_max = 0.5;
  img = render_heatmap(m, {}, {}, opt, &L);
  EXPECT_EQ(img.at<cv::Vec3b>(L.cell_center(0, 1)), cv::Vec3b(160, 160, 160));
  EXPECT_EQ(img.at<cv::Vec3b>(L.cell_center(5, 5)), heatmap_colour(0.5, 0.0, 0.5, opt.colourmap));
}

TEST(Heatmap, RejectsBadInput) {
  EXPECT_THROW(render_heatmap(cv::Mat(), {}, {}, {}), episodic::Error);
  cv::Mat1d m = cv::Mat1d::zeros(3, 3);
  EXPECT_THROW(render_heatmap(m, {"a", "b"}, {}, {}), episodic::Error);
}

TEST(ImageGrid, CellsHoldTheirImagesAndCaptionsAreDrawn) {
  std::vector<std::vector<cv::Mat>> rows(2);
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 4; ++c) rows[r].push_back(cv::Mat(16, 16, CV_8UC3, cv::Scalar(40 * c, 100 * r, 200)));
  GridOptions opt;
  opt.title = "examples";
  opt.row_captions = {"ground truth", "model"};
  opt.col_captions = {"t1", "t2", "t3", "t4"};
  opt.separator_before_col = 2;
  GridLayout L;
  cv::Mat img = render_image_grid(rows, opt, &L);
  EXPECT_EQ(L.cell_width, 64);  // 16 px frames scaled up to min_cell_px
  ASSERT_EQ(L.cells.size(), 2u);
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 4; ++c) {
      const cv::Rect cell = L.cells[r][c];
      EXPECT_EQ(img.at<cv::Vec3b>(cell.y + cell.height / 2, cell.x + cell.width / 2),
                cv::Vec3b(40 * c, 100 * r, 200));
    }
  EXPECT_GT(L.cells[0][2].x - L.cells[0][1].br().x, opt.gap);  // separator space
  cv::Mat gray;
  cv::cvtColor(img(cv::Rect(0, L.cells[0][0].y, L.cells[0][0].x, L.cell_height)), gray, cv::COLOR_BGR2GRAY);
  EXPECT_GT(cv::countNonZero(gray < 100), 20);  // the row caption

  const fs::path dir = temp_dir("grid");
  save_image_grid(rows, opt, dir / "g.png");
  EXPECT_EQ(cv::imread((dir / "g.png").string()).cols, img.cols);
  fs::remove_all(dir);
  EXPECT_THROW(render_image_grid({}, opt), episodic::Error);
}

TEST(ImageGrid, ColumnsFitTheirImagesAndCaptionsSpanLines) {
  // Panels of different aspect side by side keep their size; a caption of
  // three lines makes its row tall enough for them; rules mark row groups.
  std::vector<std::vector<cv::Mat>> rows = {
      {cv::Mat(30, 60, CV_8UC3, cv::Scalar(10, 20, 30)), cv::Mat(30, 20, CV_8UC3, cv::Scalar(200, 0, 0))},
      {cv::Mat(30, 60, CV_8UC3, cv::Scalar(0, 200, 0)), cv::Mat()}};
  GridOptions opt;
  opt.cell_height = 30;
  opt.min_cell_px = 0;
  opt.fit_column_widths = true;
  opt.row_captions = {"class 1: pushing\nsomething\nclip 7", "class 2"};
  opt.rule_before_rows = {1};
  GridLayout L;
  const cv::Mat img = render_image_grid(rows, opt, &L);
  ASSERT_EQ(L.cells.size(), 2u);
  EXPECT_EQ(L.cells[0][0].size(), cv::Size(60, 30));
  EXPECT_EQ(L.cells[0][1].size(), cv::Size(20, 30));
  EXPECT_EQ(img.at<cv::Vec3b>(L.cells[0][1].y + 15, L.cells[0][1].x + 10), cv::Vec3b(200, 0, 0));
  EXPECT_EQ(img.at<cv::Vec3b>(L.cells[1][0].y + 15, L.cells[1][0].x + 30), cv::Vec3b(0, 200, 0));
  // Three caption lines (17 px each) are taller than the 30 px cells.
  const int pitch = L.cells[1][0].y - L.cells[0][0].y;
  EXPECT_GE(pitch, 3 * 17);
  int inked_rows = 0;  // pixel rows with caption ink left of row 0's cells
  for (int y = 0; y < L.cells[1][0].y - opt.gap; ++y) {
    cv::Mat gray;
    cv::cvtColor(img(cv::Rect(0, y, L.cells[0][0].x, 1)), gray, cv::COLOR_BGR2GRAY);
    inked_rows += cv::countNonZero(gray < 100) > 0;
  }
  EXPECT_GT(inked_rows, 2 * 17);  // more than two lines' worth of text rows
  // The rule between the rows is grey across the sheet.
  std::vector<int> rule_at;
  for (int y = 0; y < img.rows; ++y)
    if (img.at<cv::Vec3b>(y, 1) == cv::Vec3b(120, 120, 120)) rule_at.push_back(y);
  ASSERT_EQ(rule_at.size(), 1u);
  EXPECT_GT(rule_at[0], L.cells[0][0].y);
  EXPECT_LT(rule_at[0], L.cells[1][0].y);
}

TEST(ImageGrid, RgbConversions) {
  const uint8_t rgb[6] = {255, 0, 0, 0, 0, 255};
  cv::Mat m = rgb_to_mat(rgb, 1, 2);
  EXPECT_EQ(m.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 255));
  EXPECT_EQ(m.at<cv::Vec3b>(0, 1), cv::Vec3b(255, 0, 0));
  const float f[3] = {1.5f, 0.5f, -1.0f};
  cv::Mat g = rgb_float_to_mat(f, 1, 1);
  EXPECT_EQ(g.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 128, 255));
}

TEST(Table, MarkdownCsvAndParseRoundTrip) {
  Table t;
  t.header = {"method", "P@1 (%)", "note"};
  t.rows = {{"raw latent", "44.3 ± 1.2", "a|b"}, {"PCA, K=11", "45.0 ± 0.9", "say \"hi\""}};
  const std::string md = t.to_markdown();
  EXPECT_NE(md.find("| method"), std::string::npos);
  EXPECT_NE(md.find("a\\|b"), std::string::npos);
  Table back = parse_markdown_table(md);
  ASSERT_EQ(back.header, t.header);
  ASSERT_EQ(back.rows, t.rows);
  EXPECT_TRUE(back.align_right[1]);  // numeric column right-aligned
  EXPECT_FALSE(back.align_right[0]);
  const std::string csv = t.to_csv();
  EXPECT_NE(csv.find("\"PCA, K=11\""), std::string::npos);
  EXPECT_NE(csv.find("\"say \"\"hi\"\"\""), std::string::npos);
  EXPECT_THROW(parse_markdown_table("| a |\n| x |\n"), episodic::Error);
  EXPECT_NE(t.to_html().find("say &quot;hi&quot;"), std::string::npos);
}

TEST(HtmlReport, WritesPageAndChecksImages) {
  const fs::path dir = temp_dir("report");
  save_png(cv::Mat(10, 10, CV_8UC3, kWhite), dir / "img" / "a.png");
  HtmlReport page("run <1>");
  page.section("Tables");
  page.markdown("Some text\nmore\n\n| a | b |\n|---|--:|\n| x | 1 |\n\n- one\n- two");
  page.image("img/a.png", "a picture");
  EXPECT_THROW(page.image("/abs/x.png"), episodic::Error);
  EXPECT_THROW(page.image("../x.png"), episodic::Error);
  const std::string html = page.html();
  EXPECT_NE(html.find("<title>run &lt;1&gt;</title>"), std::string::npos);
  EXPECT_NE(html.find("<td class=\"num\">1</td>"), std::string::npos);
  EXPECT_NE(html.find("<li>two</li>"), std::string::npos);
  EXPECT_NE(html.find("<p>Some text more</p>"), std::string::npos);
  EXPECT_NE(html.find("src=\"img/a.png\""), std::string::npos);
  page.write(dir / "index.html");
  EXPECT_EQ(episodic::read_file(dir / "index.html"), html);
  page.image("img/missing.png");
  EXPECT_THROW(page.write(dir / "index2.html"), episodic::Error);
  EXPECT_FALSE(fs::exists(dir / "index2.html"));
  fs::remove_all(dir);
}

// Renders a report in headless Chromium and checks that every image loads.
#include <gtest/gtest.h>

#include <filesystem>

#include "testing/temp_dir.h"
#include "viz/draw_util.h"
#include "viz/headless_browser.h"
#include "viz/heatmap.h"
#include "viz/html_report.h"
#include "viz/line_chart.h"

namespace fs = std::filesystem;
using namespace episodic::viz;

TEST(HtmlReportBrowser, EveryImageLoadsAndAMissingOneIsDetected) {
  auto chromium = find_chromium();
  ASSERT_TRUE(chromium) << "no Chromium (chromium or chromium-browser on PATH, or $EPISODIC_CHROMIUM); "
                           "scripts/setup.sh installs chromium";
  const fs::path dir = episodic::testing::temp_root() / "report_browser";  // the chart makes it
  fs::remove_all(dir);
  save_line_chart({Series{"a", {1, 2, 3}, {1, 4, 9}}}, {}, dir / "fig" / "chart.png");
  save_heatmap(cv::Mat1d::eye(4, 4), {"a", "b", "c", "d"}, {"a", "b", "c", "d"}, {},
               dir / "fig" / "heat.png");
  HtmlReport page("browser check");
  page.section("pictures");
  page.image("fig/chart.png", "chart");
  page.image_row({"fig/heat.png", "fig/chart.png"}, {"heat", "chart again"});
  page.write(dir / "index.html");
  PageCheck ok = check_page_images(*chromium, dir / "index.html");
  ASSERT_TRUE(ok.rendered) << ok.dom.substr(0, 500);
  EXPECT_EQ(ok.images_total, 3);
  EXPECT_EQ(ok.images_loaded, 3);

  // The check itself notices a broken image.
  fs::remove(dir / "fig" / "heat.png");
  PageCheck broken = check_page_images(*chromium, dir / "index.html");
  ASSERT_TRUE(broken.rendered);
  EXPECT_EQ(broken.images_total, 3);
  EXPECT_EQ(broken.images_loaded, 2);
  fs::remove_all(dir);
}

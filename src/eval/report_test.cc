// A whole evaluation run to files and one HTML page, rendered in headless
// Chromium with every image loaded.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <filesystem>

#include "eval/descriptor_baselines.h"
#include "eval/psnr_run.h"

#include <nlohmann/json.hpp>
#include "eval/report.h"
#include "eval/retrieval_run.h"
#include "eval/test_clips.h"
#include "testing/temp_dir.h"
#include "util/error.h"
#include "util/file_util.h"
#include "viz/headless_browser.h"

namespace fs = std::filesystem;
using namespace episodic::eval;

namespace {
PsnrResult fake_psnr_result(const InMemoryClipSet& set) {
  // Curves as a model would give them (values are inputs, not expectations).
  PsnrResult r;
  r.frames_in = r.frames_out = 5;
  PsnrTable m(10), b(10), c(5);
  for (int clip = 0; clip < 6; ++clip)
    for (int f = 0; f < 10; ++f) {
      m.add(f, (f < 5 ? 28.0 : 26.0 - f) + 0.3 * clip);
      b.add(f, 14.0 + 0.1 * clip);
      if (f >= 5) c.add(f - 5, 30.0 - f + 0.2 * clip);
    }
  r.model = m.summary();
  r.baseline = b.summary();
  r.copy_last = c.summary();
  r.clips = 6;
  for (size_t i = 0; i < 2; ++i) r.examples.push_back({set.id(i), set.read(i), set.read(i + 1)});
  return r;
}
}  // namespace

TEST(EvalReport, RetrievalAndPsnrFilesAndAPageThatRenders) {
  const fs::path dir = episodic::testing::temp_root() / "eval_report";  // the report makes it
  fs::remove_all(dir);
  const auto set = test_clips::moving_squares(3, 6, 24, 2);
  BaselineOptions bo;
  bo.names = {"pixels", "mean-frame"};
  bo.pixel.size = 6;
  bo.threads = 1;
  auto methods = descriptor_baselines(set, bo);
  RetrievalRunOptions ro;
  ro.folds = {2, 0.8, 1};
  ro.retrieval.pca_components = 4;
  ro.out_dir = dir;
  ro.data_description = "moving squares";
  ro.structure_of = {methods[0].name};
  const auto res = run_retrieval(methods, set.labels(), set.classes(), ro);
  EXPECT_EQ(res.rows.size(), 4u);  // 2 methods × (raw, PCA)
  EXPECT_TRUE(res.failures.empty());
  ASSERT_EQ(res.structure.size(), 1u);
  for (const char* f : {"retrieval.md", "retrieval.csv", "retrieval.json", "sections/retrieval.json",
                        "sections/latent-structure.json"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  const cv::Mat heat = cv::imread((dir / res.structure[0].png_raw).string());
  EXPECT_GT(heat.cols, 100);
  const std::string md = episodic::read_file(dir / "retrieval.md");
  EXPECT_NE(md.find("chance (class prior)"), std::string::npos);
  EXPECT_NE(md.find("Chance level"), std::string::npos);

  const auto t = write_psnr_outputs(fake_psnr_result(set), dir, "moving squares");
  EXPECT_EQ(t.rows.size(), 10u);
  EXPECT_EQ(t.rows[0][1], "reconstruction");
  EXPECT_EQ(t.rows[9][1], "prediction");
  EXPECT_EQ(t.rows[0][4], "—");             // no copy-last baseline for a reconstructed frame
  EXPECT_EQ(t.rows[9][4], "21.50 ± 0.37");  // frame 10: 30 − 9 + 0.2·(0..5), sample std
  const auto pj = nlohmann::json::parse(episodic::read_file(dir / "psnr.json"));
  EXPECT_FALSE(pj["positions"][0].contains("copy_last"));
  EXPECT_NEAR(pj["positions"][9]["copy_last"]["mean"].get<double>(), 21.5, 1e-9);
  const cv::Mat chart = cv::imread((dir / "psnr.png").string());
  EXPECT_EQ(chart.cols, 800);
  const cv::Mat grid = cv::imread((dir / "psnr_examples.png").string());
  EXPECT_GT(grid.rows, 4 * 64);  // 2 examples × 2 rows of cells ≥ 64 px

  const fs::path html = build_report(dir, "evaluation");
  const std::string page = episodic::read_file(html);
  EXPECT_NE(page.find("Retrieval (paper Table I)"), std::string::npos);
  EXPECT_NE(page.find("Latent structure"), std::string::npos);
  EXPECT_NE(page.find("Reconstruction and prediction"), std::string::npos);
  // Order: retrieval, structure, PSNR.
  EXPECT_LT(page.find("Retrieval (paper"), page.find("Reconstruction and"));

  auto chromium = episodic::viz::find_chromium();
  ASSERT_TRUE(chromium) << "no Chromium (chromium or chromium-browser on PATH, or $EPISODIC_CHROMIUM); "
                           "scripts/setup.sh installs chromium";
  const auto check = episodic::viz::check_page_images(*chromium, html);
  ASSERT_TRUE(check.rendered) << check.dom.substr(0, 400);
  EXPECT_EQ(check.images_total, 4);  // 2 heatmaps, chart, examples
  EXPECT_EQ(check.images_loaded, check.images_total);
  fs::remove_all(dir);
}

TEST(EvalReport, EmptyFolderIsAnError) {
  const fs::path dir = episodic::testing::temp_dir("eval_report_empty");
  EXPECT_THROW(build_report(dir, "x"), episodic::Error);
  ReportSection bad;
  bad.name = "../x";
  EXPECT_THROW(write_report_section(dir, bad), episodic::Error);
  fs::remove_all(dir);
}

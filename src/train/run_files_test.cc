// The torch-free parts of a run: metrics log, run folder, chart, data split.
#include <gtest/gtest.h>
#include <unistd.h>

#include <opencv2/core.hpp>

#include <fstream>
#include <numeric>
#include <set>

#include "train/metrics_log.h"
#include "train/run_dir.h"
#include "train/training_chart.h"
#include "train/training_data.h"
#include "util/error.h"
#include "util/file_util.h"
#include "testing/temp_dir.h"

namespace episodic {
namespace {
namespace fs = std::filesystem;

using episodic::testing::temp_dir;

TEST(MetricsLog, AppendsReadsAndDropsLaterSteps) {
  const fs::path p = temp_dir("metrics") / "metrics.jsonl";
  {
    MetricsLog log(p);
    for (int s = 1; s <= 5; ++s) log.append({{"kind", "train"}, {"step", s * 10}, {"loss", 1.0 / s}});
    log.append({{"kind", "val"}, {"step", 50}, {"loss", 0.3}});
  }
  auto r = read_metrics(p);
  ASSERT_EQ(r.size(), 6u);
  EXPECT_EQ(r[2]["step"], 30);
  EXPECT_EQ(drop_metrics_after(p, 30), 3u);
  r = read_metrics(p);
  ASSERT_EQ(r.size(), 3u);
  EXPECT_EQ(r.back()["step"], 30);
}

TEST(MetricsLog, TornLastLineIsIgnoredDamageElsewhereIsAnError) {
  const fs::path d = temp_dir("torn");
  write_file_atomic(d / "a.jsonl", "{\"kind\":\"train\",\"step\":1,\"loss\":1}\n{\"kind\":\"tr");
  EXPECT_EQ(read_metrics(d / "a.jsonl").size(), 1u);
  write_file_atomic(d / "b.jsonl",
                    "{\"kind\":\"train\",\"step\":1}\nnot json\n{\"kind\":\"train\",\"step\":2}\n");
  try {
    read_metrics(d / "b.jsonl");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("b.jsonl:2"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(read_metrics(d / "missing.jsonl").empty());
}

TEST(RunDir, FindsAndPrunesOnlyCheckpoints) {
  const fs::path d = temp_dir("rundir");
  RunDir run(d);
  EXPECT_FALSE(run.latest_checkpoint());
  for (int64_t s : {100, 20, 300, 4000}) write_file_atomic(run.checkpoint_path(s), "x");
  write_file_atomic(d / "model.pt", "m");
  write_file_atomic(d / "ckpt-notes.pt", "n");
  auto all = run.checkpoints();
  ASSERT_EQ(all.size(), 4u);
  EXPECT_EQ(all.front().step, 20);
  EXPECT_EQ(run.latest_checkpoint()->step, 4000);
  EXPECT_EQ(run.checkpoint_path(4000).filename(), "ckpt-00004000.pt");
  run.prune_checkpoints(2);
  all = run.checkpoints();
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all.front().step, 300);
  EXPECT_TRUE(fs::exists(d / "model.pt"));
  EXPECT_TRUE(fs::exists(d / "ckpt-notes.pt"));
}

TEST(TrainingChart, DrawsThreePanels) {
  std::vector<nlohmann::json> recs;
  for (int s = 1; s <= 20; ++s) recs.push_back({{"kind", "train"}, {"step", s}, {"loss", 1.0 / s}});
  recs.push_back({{"kind", "val"},
                  {"step", 10},
                  {"loss", 0.2},
                  {"psnr_recon", {20, 21, 21, 20, 19}},
                  {"psnr_recon_std", {1, 1, 1, 1, 1}},
                  {"psnr_pred", {18, 17, 16, 15, 14}},
                  {"psnr_pred_std", {1, 1, 1, 1, 1}},
                  {"psnr_baseline", std::vector<double>(10, 12.0)}});
  cv::Mat img = render_training_chart(recs);
  EXPECT_EQ(img.type(), CV_8UC3);
  EXPECT_GE(img.cols, 3 * img.rows / 2);
  // Not blank: some pixels differ from the white background.
  cv::Mat gray;
  cv::extractChannel(img, gray, 0);
  EXPECT_LT(cv::countNonZero(gray == 255), gray.rows * gray.cols);
  const fs::path png = temp_dir("chart") / "training.png";
  save_training_chart(recs, png);
  EXPECT_GT(fs::file_size(png), 1000u);
  EXPECT_THROW(render_training_chart({}), Error);
}

TEST(DataSplit, UsesTheDatasetSplitElseHoldsOutBySeed) {
  DataOptions o;
  std::vector<std::string> s = {"train", "validation", "train", "test", "validation", "train"};
  DataSplit a = split_clips(s, o);
  EXPECT_EQ(a.train, (std::vector<size_t>{0, 2, 5}));
  EXPECT_EQ(std::set<size_t>(a.val.begin(), a.val.end()), (std::set<size_t>{1, 4}));

  o.val_fraction = 0.25;
  DataSplit b = split_clips(std::vector<std::string>(40, ""), o);
  EXPECT_EQ(b.val.size(), 10u);
  EXPECT_EQ(b.train.size(), 30u);
  std::set<size_t> all(b.train.begin(), b.train.end());
  for (size_t v : b.val) EXPECT_TRUE(all.insert(v).second) << "clip " << v << " in both";
  EXPECT_EQ(all.size(), 40u);
  DataSplit c = split_clips(std::vector<std::string>(40, ""), o);
  EXPECT_EQ(b.val, c.val);
  o.val_seed = 7;
  EXPECT_NE(split_clips(std::vector<std::string>(40, ""), o).val, b.val);
  o.val_max_clips = 3;
  EXPECT_EQ(split_clips(std::vector<std::string>(40, ""), o).val.size(), 3u);
}

}  // namespace
}  // namespace episodic

// `eval act` on a small dataset written by the synthetic generator: the
// scores are in range and agree with each other, and a dataset without the
// truth it needs is refused with the file named.
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "data/synth.h"
#include "robot/act_eval.h"
#include "testing/temp_dir.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic::robot {
namespace {
namespace fs = std::filesystem;

class ActEval : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new episodic::testing::TempDir;
    SynthDatasetOptions o;
    o.out = tmp_->path / "synth";
    o.per_class = 1;
    o.val_per_class = 1;
    o.width = 96;
    o.height = 96;
    o.min_frames = o.max_frames = 24;
    o.threads = 2;
    write_synth_dataset(o);
  }
  static void TearDownTestSuite() { delete tmp_; }
  static episodic::testing::TempDir* tmp_;
};
episodic::testing::TempDir* ActEval::tmp_ = nullptr;

TEST_F(ActEval, ScoresEveryClipOfTheSplit) {
  ActEvalOptions o;
  o.data = tmp_->path / "synth";
  o.threads = 2;
  o.sheets = tmp_->path / "sheets";
  const ActEvalSummary s = evaluate_act(o);
  // A sheet per clip: 6 of the 24 frames at twice their size, 4 to a row,
  // under a title bar.
  for (const auto& c : s.per_clip) {
    const cv::Mat sheet = cv::imread((o.sheets / ("flow-" + c.id + ".png")).string());
    ASSERT_FALSE(sheet.empty()) << c.id;
    EXPECT_EQ(sheet.cols, 4 * 2 * 96) << c.id;
    EXPECT_EQ(sheet.rows, 18 + 2 * 2 * 96) << c.id;
  }
  EXPECT_EQ(s.clips, 12);  // one validation clip per class
  EXPECT_EQ(s.width, 96);
  EXPECT_EQ(s.height, 96);
  ASSERT_EQ(s.per_clip.size(), 12u);
  EXPECT_EQ(s.turning_clips, 2);
  EXPECT_EQ(s.depth_clips, 2);
  int found = 0;
  for (const auto& c : s.per_clip) {
    EXPECT_EQ(c.frames, 24);
    EXPECT_GE(c.tracked_fraction, 0);
    EXPECT_LE(c.tracked_fraction, 1);
    if (c.scene_error_px <= 10) ++found;
    EXPECT_EQ(std::isnan(c.angle_true_deg), c.class_index != 6 && c.class_index != 7);
    EXPECT_EQ(std::isnan(c.scale_true), c.class_index != 4 && c.class_index != 5);
    if (c.class_index == 4) EXPECT_GT(c.scale_true, 1.5);  // closer: the object grows
  }
  EXPECT_DOUBLE_EQ(s.found_pct, 100.0 * found / 12);
  // The size change's error: the median (here of two clips, their mean) of
  // |ln(estimated / true)|, as a factor.
  std::vector<double> off;
  for (const auto& c : s.per_clip)
    if (!std::isnan(c.scale_true)) off.push_back(std::abs(std::log(c.scale_est / c.scale_true)));
  ASSERT_EQ(off.size(), 2u);
  EXPECT_NEAR(s.scale_off, std::exp(0.5 * (off[0] + off[1])), 1e-9);
  EXPECT_GE(s.scale_off, 1.0);
  EXPECT_LE(s.mean_px, s.p90_px + 1e-9);
  // The clean clips: the flow tracker is within a few pixels.
  EXPECT_LT(s.mean_px, 4.0);
  EXPECT_GE(s.found_pct, 75.0);

  const std::string table = act_eval_table({s});
  EXPECT_NE(table.find("| flow | 12 | 96x96 |"), std::string::npos) << table;
  const nlohmann::json j = act_eval_json(s);
  EXPECT_EQ(j["per_clip"].size(), 12u);
  EXPECT_EQ(j["tracker"], "flow");
  EXPECT_DOUBLE_EQ(j["scale_off_factor_median"].get<double>(), s.scale_off);

  o.tracker = Tracker::kBlob;
  o.limit = 3;
  const ActEvalSummary b = evaluate_act(o);
  EXPECT_EQ(b.clips, 3);
  EXPECT_EQ(b.tracker, Tracker::kBlob);
}

TEST_F(ActEval, RefusesADatasetWithoutTheTruthItNeeds) {
  ActEvalOptions o;
  o.data = tmp_->path / "nothing";
  try {
    evaluate_act(o);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("episodic-synth.json"), std::string::npos) << e.what();
  }
  // A truth of six numbers per frame (without radius and angle).
  const fs::path old = tmp_->path / "old";
  fs::copy(tmp_->path / "synth", old, fs::copy_options::recursive);
  nlohmann::json meta = nlohmann::json::parse(read_file(old / "episodic-synth.json"));
  for (auto& c : meta["clips"])
    for (auto& obj : c["objects"])
      for (auto& f : obj) {
        f.erase(f.size() - 1);
        f.erase(f.size() - 1);
      }
  write_file_atomic(old / "episodic-synth.json", meta.dump());
  o.data = old;
  try {
    evaluate_act(o);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("radius and angle"), std::string::npos) << e.what();
  }
  write_file_atomic(old / "episodic-synth.json", "{not json");
  EXPECT_THROW(evaluate_act(o), Error);
}

}  // namespace
}  // namespace episodic::robot

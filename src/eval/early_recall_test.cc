// Early recall: the prefix sampling rule, and the protocol on clips whose
// class is their motion (a square moving right or left), where frame
// differences separate the classes once two frames are seen and a still
// frame cannot.
#include <gtest/gtest.h>

#include <filesystem>
#include <random>

#include "eval/early_recall.h"
#include "eval/report.h"
#include "testing/temp_dir.h"
#include "util/error.h"
#include "video/clip.h"

namespace episodic::eval {
namespace {

Clip numbered(int frames) {
  Clip c;
  c.frames = frames;
  c.height = c.width = 4;
  c.rgb.resize(c.frame_bytes() * frames);
  for (int t = 0; t < frames; ++t) {
    std::fill(c.frame(t), c.frame(t) + c.frame_bytes(), static_cast<uint8_t>(t));
    c.source_frame_index.push_back(t);
  }
  return c;
}

TEST(EarlyRecall, PrefixFollowsTheTrainingRuleAndRepeatsShortPrefixes) {
  const Clip c = numbered(20);
  EXPECT_EQ(observed_prefix(c, 1.0, 10).source_frame_index, sample_frame_indices(20, 10));
  EXPECT_EQ(observed_prefix(c, 0.5, 10).source_frame_index, sample_frame_indices(10, 10));
  EXPECT_EQ(observed_prefix(c, 0.1, 10).source_frame_index, (std::vector<int>{0, 0, 0, 0, 0, 1, 1, 1, 1, 1}));
  EXPECT_EQ(observed_prefix(c, 0.0, 3).source_frame_index, (std::vector<int>{0, 0, 0}));
  const Clip p = observed_prefix(c, 0.25, 10);  // 5 frames seen
  EXPECT_EQ(p.frame(9)[0], 4);
}

// A bright square crossing a dark frame, to the right (class 0) or left (1).
Clip moving_square(int label, int start, int frames) {
  Clip c;
  c.frames = frames;
  c.height = c.width = 16;
  c.rgb.assign(c.frame_bytes() * frames, 20);
  for (int t = 0; t < frames; ++t) {
    const int x = label == 0 ? start + t / 2 : 11 - start - t / 2;
    for (int y = 6; y < 10; ++y)
      for (int dx = 0; dx < 4; ++dx) {
        uint8_t* px = c.frame(t) + (y * 16 + std::clamp(x + dx, 0, 15)) * 3;
        px[0] = px[1] = px[2] = 230;
      }
    c.source_frame_index.push_back(t);
  }
  return c;
}

TEST(EarlyRecall, FrameDifferencesNeedMotionAndTheModelCurvesAreComplete) {
  std::vector<EarlyClip> clips;
  std::mt19937 rng(3);
  for (int i = 0; i < 16; ++i) {
    const int label = i % 2;
    clips.push_back(
        {"c" + std::to_string(i), label, moving_square(label, static_cast<int>(rng() % 3), 16 + (i % 4))});
  }
  torch::manual_seed(1);
  CompositeModel model(preset("tiny"));
  EarlyRecallOptions opt;
  opt.folds.folds = 3;
  opt.pixel_size = 8;
  const EarlyRecallResult r = evaluate_early_recall(model, clips, opt);
  ASSERT_EQ(r.points.size(), 11u);
  EXPECT_EQ(r.points.front(), "one frame");
  ASSERT_EQ(r.curves.size(), 3u);
  const auto& diff = r.curves.back();
  EXPECT_EQ(diff.method, "frame differences");
  EXPECT_DOUBLE_EQ(diff.p1.back().mean, 1.0);  // the whole clip: its motion
  // A still frame has no differences: nothing to match but ties.
  EXPECT_LT(diff.p1.front().mean, 0.9);
  for (const auto& c : r.curves)
    for (size_t p = 0; p < r.points.size(); ++p) {
      EXPECT_GE(c.p1[p].mean, 0.0);
      EXPECT_LE(c.p1[p].mean, 1.0);
      EXPECT_LE(c.map[p].mean, 1.0);
    }
  const std::string md = early_recall_markdown(r, opt);
  EXPECT_NE(md.find("| one frame |"), std::string::npos);
  EXPECT_NE(md.find("chance level"), std::string::npos);
  // Written: the files, and a section of the folder's report page.
  const episodic::testing::TempDir dir;
  write_early_recall(r, opt, dir.path);
  for (const char* f : {"early.md", "early.csv", "early.json", "early.png"})
    EXPECT_TRUE(std::filesystem::exists(dir.path / f)) << f;
  const auto sections = read_report_sections(dir.path);
  ASSERT_EQ(sections.size(), 1u);
  EXPECT_EQ(sections[0].name, "early-recall");
  EXPECT_NE(sections[0].markdown.find("| one frame |"), std::string::npos);
  ASSERT_EQ(sections[0].images.size(), 1u);
  EXPECT_EQ(sections[0].images[0].path, "early.png");
  build_report(dir.path, "early recall");
  EXPECT_TRUE(std::filesystem::exists(dir.path / "index.html"));
  EXPECT_THROW(evaluate_early_recall(model, {clips[0]}, opt), Error);
}

}  // namespace
}  // namespace episodic::eval

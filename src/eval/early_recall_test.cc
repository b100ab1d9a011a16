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
#include "util/file_util.h"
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

// Object k: a square of colour k at a random place on grey noise; the
// square moves. A colour histogram of the first frame finds the same object.
Clip coloured_square(int object, uint32_t seed) {
  static const uint8_t colours[4][3] = {{220, 40, 40}, {40, 200, 60}, {50, 70, 230}, {230, 210, 40}};
  std::mt19937 rng(seed);
  Clip c;
  c.frames = 12;
  c.height = c.width = 16;
  c.rgb.resize(c.frame_bytes() * c.frames);
  const int x0 = static_cast<int>(rng() % 8), y0 = static_cast<int>(rng() % 8);
  for (int t = 0; t < c.frames; ++t) {
    uint8_t* f = c.frame(t);
    for (size_t i = 0; i < c.frame_bytes(); ++i) f[i] = static_cast<uint8_t>(100 + rng() % 40);
    for (int y = y0; y < y0 + 6; ++y)
      for (int x = x0; x < x0 + 6; ++x) {
        uint8_t* px = f + (y * 16 + std::min(15, x + t / 3)) * 3;
        for (int k = 0; k < 3; ++k) px[k] = colours[object][k];
      }
    c.source_frame_index.push_back(t);
  }
  return c;
}

TEST(StillRecall, AColourHistogramFindsTheSameObjectAndEverythingIsWritten) {
  std::vector<EarlyClip> clips;
  for (int i = 0; i < 24; ++i)
    clips.push_back({"c" + std::to_string(i), i % 4, coloured_square(i % 4, 10 + i)});
  torch::manual_seed(1);
  CompositeModel model(preset("tiny"));
  StillRecallOptions opt;
  opt.folds.folds = 3;
  opt.pixel_size = 8;
  opt.examples = 3;
  const StillRecallResult r = evaluate_still_recall(model, clips, opt);
  ASSERT_EQ(r.rows.size(), 3u);
  EXPECT_EQ(r.objects, 4);
  EXPECT_EQ(r.clips, 24);
  EXPECT_DOUBLE_EQ(r.rows[2].p1.mean, 1.0);  // the histogram: colour is the object
  EXPECT_NEAR(r.chance.precision_first.mean, 0.25, 0.1);
  for (const auto& row : r.rows) {
    EXPECT_GE(row.p1.mean, 0.0);
    EXPECT_LE(row.map.mean, 1.0);
  }
  ASSERT_EQ(r.examples.size(), 3u);
  EXPECT_EQ(r.examples[0].matches.size(), 3u);
  EXPECT_TRUE(r.examples[0].same[2]);
  const episodic::testing::TempDir dir;
  write_still_recall(r, opt, dir.path);
  for (const char* f : {"still.md", "still.csv", "still.json", "still.png"})
    EXPECT_TRUE(std::filesystem::exists(dir.path / f)) << f;
  const auto sections = read_report_sections(dir.path);
  ASSERT_EQ(sections.size(), 1u);
  EXPECT_EQ(sections[0].name, "still-recall");
  EXPECT_NE(sections[0].markdown.find("same object P@1"), std::string::npos);
  EXPECT_THROW(evaluate_still_recall(model, {clips[0]}, opt), Error);
}

TEST(StillRecall, ObjectNamesFromTheSyntheticTruthOrThe20bnPlaceholders) {
  const episodic::testing::TempDir dir;
  // 20BN-v2 annotations: the first placeholder, lower case, without its article.
  write_file_atomic(
      dir.path / "something-something-v2-validation.json",
      R"([{"id": "7", "label": "x", "template": "Pushing [something]", "placeholders": ["A Red Cup"]},
                        {"id": "8", "label": "y", "template": "Pushing [something]", "placeholders": ["the pen", "box"]},
                        {"id": "9", "label": "z", "template": "Pushing [something]"}])");
  std::string source;
  auto names = read_clip_objects(dir.path, &source);
  EXPECT_EQ(names.size(), 2u);
  EXPECT_EQ(names["7"], "red cup");
  EXPECT_EQ(names["8"], "pen");
  EXPECT_NE(source.find("placeholders"), std::string::npos);
  // The synthetic truth wins when it names the objects.
  write_file_atomic(dir.path / "episodic-synth.json",
                    R"({"clips": [{"id": "7", "object_names": ["ladybird-textured arrow", "oval"]}]})");
  names = read_clip_objects(dir.path, &source);
  EXPECT_EQ(names.size(), 1u);
  EXPECT_EQ(names["7"], "ladybird-textured arrow");
  EXPECT_NE(source.find("object_names"), std::string::npos);
  // A synthetic truth that predates the names: an error, not the placeholders' colour words.
  write_file_atomic(dir.path / "episodic-synth.json", R"({"clips": [{"id": "7"}]})");
  EXPECT_THROW(read_clip_objects(dir.path, nullptr), Error);
  // Neither: a clear error naming the folder.
  const episodic::testing::TempDir empty;
  try {
    read_clip_objects(empty.path, nullptr);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(empty.path.string()), std::string::npos);
  }
}

}  // namespace
}  // namespace episodic::eval

#include "robot/object_trajectory.h"

#include <cstdio>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "video/frame_sequence.h"
#include "robot/test_scene.h"
#include "util/error.h"

namespace episodic::robot {
namespace {
namespace fs = std::filesystem;
using testing::Action;

double mean_error(const ObjectTrajectory& tr, const testing::Scene& s) {
  double e = 0;
  for (size_t i = 0; i < tr.points.size(); ++i) {
    const cv::Point2d d = tr.points[i].center - s.truth[i];
    e += std::hypot(d.x, d.y);
  }
  return e / tr.points.size();
}

struct Case {
  const char* name;
  Action action;
  bool distractor;
  int rest_frames;
  bool colour = true;  ///< use the colour model (false: foreground blobs only)
  bool hand = false;
  double noise = 0;
  bool occluder = false;
  /// Mean error limit of the flow tracker (the blob tracker's is 3 px).
  double flow_limit = 3.0;
};

class ExtractSynthetic : public ::testing::TestWithParam<Case> {};

// Both trackers: the blob method these scenes were made for, and the flow
// tracker (the default), which must not lose what the blob method does.
TEST_P(ExtractSynthetic, MeanErrorUnderThreePixels) {
  const Case c = GetParam();
  for (const Tracker tracker : {Tracker::kBlob, Tracker::kFlow}) {
    SCOPED_TRACE(to_string(tracker));
    testing::SceneSpec spec;
    spec.action = c.action;
    spec.distractor = c.distractor;
    spec.rest_frames = c.rest_frames;
    spec.hand = c.hand;
    spec.noise = c.noise;
    spec.occluder = c.occluder;
    const testing::Scene s = testing::make_scene(spec);
    TrajectoryOptions opt;
    opt.tracker = tracker;
    opt.use_colour_model = c.colour;
    const ObjectTrajectory tr = extract_object_trajectory(s.frames, 24.0, opt);
    EXPECT_EQ(tr.tracker, tracker);
    ASSERT_TRUE(tr.found());
    ASSERT_EQ(tr.points.size(), s.frames.size());
    EXPECT_EQ(tr.width, 128);
    EXPECT_EQ(tr.height, 128);
    const double err = mean_error(tr, s);
    EXPECT_LT(err, tracker == Tracker::kBlob ? 3.0 : c.flow_limit)
        << c.name << ": detected " << tr.detected_fraction();
    std::printf("  %-28s %s: mean error %.2f px, detected %.0f %%\n", c.name, to_string(tracker), err,
                100 * tr.detected_fraction());
    for (size_t i = 0; i < tr.points.size(); ++i) {
      EXPECT_EQ(tr.points[i].frame, static_cast<int>(i));
      EXPECT_NEAR(tr.points[i].t, i / 24.0, 1e-12);
      EXPECT_GE(tr.points[i].confidence, 0.0);
      EXPECT_LE(tr.points[i].confidence, 1.0);
    }
    // The object is mostly seen directly, not guessed.
    EXPECT_GT(tr.detected_fraction(), 0.6) << c.name;
    // Direction and size of the motion.
    const cv::Point2d want = s.truth.back() - s.truth.front();
    const cv::Point2d got = tr.displacement();
    EXPECT_LT(std::hypot(got.x - want.x, got.y - want.y), 4.0) << c.name;
  }
}

INSTANTIATE_TEST_SUITE_P(
    Actions, ExtractSynthetic,
    ::testing::Values(
        Case{"translate", Action::kTranslate, false, 0},
        Case{"translate_distractor", Action::kTranslate, true, 0}, Case{"lift", Action::kLift, false, 0},
        Case{"lift_distractor", Action::kLift, true, 0}, Case{"approach", Action::kApproach, false, 0},
        Case{"approach_distractor", Action::kApproach, true, 0}, Case{"rotate", Action::kRotate, false, 0},
        Case{"rotate_distractor", Action::kRotate, true, 0},
        // Rests where it starts for more than half the clip: the
        // plain median background would hold it there.
        Case{"translate_long_rest", Action::kTranslate, true, 28},
        // Background subtraction alone, as for an object whose
        // colours are also the background's.
        Case{"translate_distractor_nocolour", Action::kTranslate, true, 0, false},
        Case{"lift_distractor_nocolour", Action::kLift, true, 0, false},
        Case{"rotate_distractor_nocolour", Action::kRotate, true, 0, false},
        Case{"translate_long_rest_nocolour", Action::kTranslate, true, 28, false},
        // Camera noise; an arm that reaches in and pushes.
        Case{"translate_noise", Action::kTranslate, true, 0, true, false, 6.0},
        Case{"rotate_noise", Action::kRotate, true, 0, true, false, 6.0},
        Case{"push_with_hand", Action::kTranslate, true, 0, true, true, 3.0},
        // Passes behind a bar for a few frames.
        Case{"translate_occluded", Action::kTranslate, true, 0, true, false, 3.0, true},
        // The flow tracker carries the object behind the bar by the motion
        // it had, a little off where the bar hides it (3.6 px).
        Case{"translate_occluded_nocolour", Action::kTranslate, true, 0, false, false, 3.0, true, 4.0}),
    [](const ::testing::TestParamInfo<Case>& i) { return std::string(i.param.name); });

TEST(ExtractTrajectory, StillFramesHaveNoMovingObject) {
  testing::SceneSpec spec;
  spec.distractor = true;
  testing::Scene s = testing::make_scene(spec);
  std::vector<cv::Mat> still(20, s.frames[0]);
  const ObjectTrajectory tr = extract_object_trajectory(still, 30.0);
  EXPECT_FALSE(tr.found());
  EXPECT_TRUE(tr.points.empty());
}

TEST(ExtractTrajectory, LargeFramesAreReportedInTheirOwnPixels) {
  // The same action at 512 px, processed at 128 px, reported at 512 px.
  testing::SceneSpec spec;
  spec.size = 512;
  spec.from = {120, 280};
  spec.to = {384, 224};
  testing::Scene s = testing::make_scene(spec);
  TrajectoryOptions opt;
  opt.max_side = 128;
  const ObjectTrajectory tr = extract_object_trajectory(s.frames, 30.0, opt);
  ASSERT_TRUE(tr.found());
  EXPECT_EQ(tr.width, 512);
  EXPECT_LT(mean_error(tr, s), 4 * 3.0);
}

TEST(ExtractTrajectory, RejectsBadInput) {
  std::vector<cv::Mat> one{cv::Mat(8, 8, CV_8UC3, cv::Scalar(0))};
  EXPECT_THROW(extract_object_trajectory(one, 30.0), Error);
  std::vector<cv::Mat> mixed{cv::Mat(8, 8, CV_8UC3), cv::Mat(9, 8, CV_8UC3)};
  EXPECT_THROW(extract_object_trajectory(mixed, 30.0), Error);
  std::vector<cv::Mat> two{cv::Mat(8, 8, CV_8UC3), cv::Mat(8, 8, CV_8UC3)};
  EXPECT_THROW(extract_object_trajectory(two, 0.0), Error);
  std::vector<cv::Mat> fl{cv::Mat(8, 8, CV_32FC3), cv::Mat(8, 8, CV_32FC3)};
  EXPECT_THROW(extract_object_trajectory(fl, 30.0), Error);
}

class FrameFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("episodic_robot_frames_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
            "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(FrameFiles, FolderIsReadInNumericOrderAndTracked) {
  testing::SceneSpec spec;
  spec.frames = 30;
  testing::Scene s = testing::make_scene(spec);
  // Names whose lexical order differs from the numeric one.
  for (size_t i = 0; i < s.frames.size(); ++i)
    ASSERT_TRUE(cv::imwrite((dir_ / ("frame_" + std::to_string(i) + ".png")).string(), s.frames[i]));
  ReadFramesOptions ro;
  ro.folder_fps = 15;
  FrameSequence seq = read_all_frames(dir_, ro);
  ASSERT_EQ(seq.frames.size(), s.frames.size());
  EXPECT_EQ(seq.fps, 15);
  EXPECT_EQ(seq.scale, 1.0);
  for (size_t i = 0; i < s.frames.size(); ++i)
    EXPECT_EQ(cv::norm(seq.frames[i], s.frames[i], cv::NORM_INF), 0) << i;
  const ObjectTrajectory tr = extract_object_trajectory(seq.frames, seq.fps);
  ASSERT_TRUE(tr.found());
  EXPECT_LT(mean_error(tr, s), 3.0);
  EXPECT_NEAR(tr.points.back().t, 29 / 15.0, 1e-12);
}

TEST_F(FrameFiles, VideoFileIsReadWholeAndDownscaled) {
  testing::SceneSpec spec;
  spec.frames = 40;
  spec.size = 256;
  spec.from = {60, 140};
  spec.to = {192, 112};
  testing::Scene s = testing::make_scene(spec);
  const fs::path video = dir_ / "clip.avi";
  cv::VideoWriter w(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 20.0, {256, 256});
  ASSERT_TRUE(w.isOpened());
  for (const auto& f : s.frames) w.write(f);
  w.release();
  ReadFramesOptions ro;
  ro.max_side = 128;
  FrameSequence seq = read_all_frames(video, ro);
  ASSERT_EQ(seq.frames.size(), 40u);
  EXPECT_NEAR(seq.fps, 20.0, 1e-6);
  EXPECT_EQ(seq.frames[0].cols, 128);
  EXPECT_EQ(seq.source_width, 256);
  EXPECT_DOUBLE_EQ(seq.scale, 0.5);
  const ObjectTrajectory tr = extract_object_trajectory(seq.frames, seq.fps);
  ASSERT_TRUE(tr.found());
  // Truth in the downscaled frame's pixels.
  double e = 0;
  for (size_t i = 0; i < tr.points.size(); ++i) {
    const cv::Point2d t = (s.truth[i] + cv::Point2d(0.5, 0.5)) * seq.scale - cv::Point2d(0.5, 0.5);
    e += std::hypot(tr.points[i].center.x - t.x, tr.points[i].center.y - t.y);
  }
  EXPECT_LT(e / tr.points.size(), 3.0);

  // A segment: 1.0 s <= t < 1.5 s at 20 fps.
  ro.start_s = 1.0;
  ro.end_s = 1.5;
  FrameSequence part = read_all_frames(video, ro);
  EXPECT_EQ(part.frames.size(), 10u);
  EXPECT_NEAR(part.start_s, 1.0, 1e-9);
}

TEST_F(FrameFiles, BadSourcesNameTheProblem) {
  try {
    read_all_frames(dir_ / "missing.mp4");
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("missing.mp4"), std::string::npos) << e.what();
  }
  EXPECT_THROW(read_all_frames(dir_), Error);  // empty folder
  const fs::path junk = dir_ / "junk.mp4";
  {
    std::FILE* f = std::fopen(junk.c_str(), "wb");
    std::fputs("not a video", f);
    std::fclose(f);
  }
  EXPECT_THROW(read_all_frames(junk), Error);
  const fs::path bad_img_dir = dir_ / "imgs";
  fs::create_directories(bad_img_dir);
  {
    std::FILE* f = std::fopen((bad_img_dir / "0001.png").c_str(), "wb");
    std::fputs("not a png", f);
    std::fclose(f);
  }
  EXPECT_THROW(read_all_frames(bad_img_dir), Error);
}

}  // namespace
}  // namespace episodic::robot

#include "robot/motion_plan.h"

#include <cmath>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "robot/plan_output.h"
#include "robot/scene_object.h"
#include "robot/test_scene.h"
#include "util/error.h"

namespace episodic::robot {
namespace {

FrameSequence episode_of(const testing::Scene& s, double fps) {
  FrameSequence seq;
  seq.frames = s.frames;
  seq.fps = fps;
  seq.source_width = s.frames[0].cols;
  seq.source_height = s.frames[0].rows;
  return seq;
}

TEST(SalientObject, FindsTheObjectOnATexturedTable) {
  testing::SceneSpec spec;
  spec.size = 256;
  spec.from = spec.to = {100, 180};
  spec.frames = 1;
  const testing::Scene s = testing::make_scene(spec);
  auto o = find_salient_object(s.frames[0]);
  ASSERT_TRUE(o.has_value());
  EXPECT_NEAR(o->center.x, 100, 2.0);
  EXPECT_NEAR(o->center.y, 180, 2.0);
  EXPECT_TRUE(o->box.contains({100, 180}));
}

TEST(SalientObject, PlainImageHasNone) {
  cv::Mat plain(64, 64, CV_8UC3, cv::Scalar(90, 120, 100));
  EXPECT_FALSE(find_salient_object(plain).has_value());
  EXPECT_THROW(find_salient_object(cv::Mat()), Error);
}

TEST(MotionPlan, StartsAtTheSceneObjectAndKeepsTheDemonstratedDisplacement) {
  testing::SceneSpec spec;  // 128 px, (30,70) -> (96,56), 48 frames
  spec.distractor = true;
  spec.rest_frames = 6;
  const testing::Scene ep = testing::make_scene(spec);
  const cv::Size scene_size(256, 256);  // twice the episode's resolution
  const cv::Point2d object(60, 200);
  const MotionPlan plan = plan_motion(episode_of(ep, 24.0), scene_size, object);

  EXPECT_DOUBLE_EQ(plan.scale_x, 2.0);
  EXPECT_DOUBLE_EQ(plan.scale_y, 2.0);
  // Rest at the start trimmed: the demonstration starts as the object moves.
  EXPECT_LT(plan.demonstration.size(), static_cast<int>(ep.frames.size()));
  ASSERT_GE(plan.adapted.size(), 3);
  EXPECT_DOUBLE_EQ(plan.adapted.at(0, 0), object.x);
  EXPECT_DOUBLE_EQ(plan.adapted.at(0, 1), object.y);
  const cv::Point2d want = (ep.truth.back() - ep.truth.front()) * 2.0;  // (132, -28)
  EXPECT_NEAR(plan.scene_displacement.x, want.x, 3.0);
  EXPECT_NEAR(plan.scene_displacement.y, want.y, 3.0);
  const int last = plan.adapted.size() - 1;
  EXPECT_NEAR(plan.adapted.at(last, 0), object.x + want.x, 0.02 * std::hypot(want.x, want.y) + 3);
  EXPECT_NEAR(plan.adapted.at(last, 1), object.y + want.y, 0.02 * std::hypot(want.x, want.y) + 3);
  // Timestamps at the episode's frame rate.
  EXPECT_NEAR(plan.adapted.t[1] - plan.adapted.t[0], 1 / 24.0, 1e-12);
  EXPECT_NEAR(plan.adapted.t.back(), plan.demonstration.t.back(), 1e-9);
  // The shape: the true path, scaled and moved to the object, sampled at the
  // same times (truth frame = first demonstration frame + t * fps).
  const int f0 = plan.first_frame;
  EXPECT_GT(f0, 0);
  double se = 0;
  for (int k = 0; k < plan.adapted.size(); ++k) {
    const int f = std::min<int>(ep.truth.size() - 1,
                                f0 + static_cast<int>(std::lround(plan.adapted.t[k] * 24)));
    const cv::Point2d t = object + (ep.truth[f] - ep.truth[0]) * 2.0;
    se += std::pow(plan.adapted.at(k, 0) - t.x, 2) + std::pow(plan.adapted.at(k, 1) - t.y, 2);
  }
  EXPECT_LT(std::sqrt(se / plan.adapted.size()), 4.0);

  // Outputs.
  const std::string csv = trajectory_csv(plan.adapted);
  std::istringstream in(csv);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "t,x,y,z_rel,angle_deg");
  int rows = 0;
  while (std::getline(in, line)) ++rows;
  EXPECT_EQ(rows, plan.adapted.size());
  const nlohmann::json j = nlohmann::json::parse(plan_json(plan).dump());
  ASSERT_EQ(j["trajectory"].size(), static_cast<size_t>(plan.adapted.size()));
  EXPECT_DOUBLE_EQ(j["trajectory"][0]["x"].get<double>(), object.x);
  EXPECT_EQ(j["demonstration"]["extracted"].size(), ep.frames.size());
  cv::Mat scene(scene_size, CV_8UC3, cv::Scalar(100, 110, 90));
  const cv::Mat pic = render_plan(scene, ep.frames[0], plan, "scene", "episode", 256);
  EXPECT_EQ(pic.rows, 256 + 28);
  EXPECT_EQ(pic.cols, 256 + 4 + 256);
  // The adapted path is drawn: the scene panel is no longer uniform.
  cv::Mat left = pic(cv::Rect(0, 28, 256, 256));
  cv::Scalar mean, sd;
  cv::meanStdDev(left, mean, sd);
  EXPECT_GT(sd[0] + sd[1] + sd[2], 1.0);
}

// The plan carries relative depth and angle (1 and 0 at the start), and
// metres in the camera frame when a table distance is given.
TEST(MotionPlan, DepthAngleAndMetres) {
  testing::SceneSpec spec;
  spec.action = testing::Action::kApproach;
  const testing::Scene s = testing::make_scene(spec);
  FrameSequence seq;
  seq.frames = s.frames;
  seq.fps = 24;
  PlanOptions po;
  po.camera.table_distance = 0.8;
  po.camera.fx = 200;
  const cv::Point2d object(50, 40);
  const MotionPlan plan = plan_motion(seq, {128, 128}, object, po);
  ASSERT_EQ(plan.adapted.dims, 4);
  EXPECT_DOUBLE_EQ(plan.adapted.at(0, 2), 1.0);
  EXPECT_DOUBLE_EQ(plan.adapted.at(0, 3), 0.0);
  // Approaching the camera: the object grows, its depth falls.
  EXPECT_LT(plan.depth_ratio, 0.7);
  EXPECT_LT(plan.adapted.at(plan.adapted.size() - 1, 2), 0.75);
  ASSERT_EQ(plan.metric.dims, 3);
  ASSERT_EQ(plan.metric.size(), plan.adapted.size());
  EXPECT_DOUBLE_EQ(plan.fy, 200);  // fy defaults to fx
  EXPECT_DOUBLE_EQ(plan.cx, 63.5);
  EXPECT_NEAR(plan.metric.at(0, 0), (50 - 63.5) * 0.8 / 200, 1e-12);
  EXPECT_NEAR(plan.metric.at(0, 1), (40 - 63.5) * 0.8 / 200, 1e-12);
  EXPECT_NEAR(plan.metric.at(0, 2), 0.8, 1e-12);
  const std::string csv = trajectory_csv(plan.adapted, &plan.metric);
  EXPECT_EQ(csv.substr(0, csv.find('\n')), "t,x,y,z_rel,angle_deg,X_m,Y_m,Z_m");
  const nlohmann::json j = plan_json(plan);
  EXPECT_DOUBLE_EQ(j["camera"]["table_distance_m"].get<double>(), 0.8);
  EXPECT_TRUE(j["units"].contains("X_m, Y_m, Z_m"));
  EXPECT_TRUE(j["trajectory"][0].contains("Z_m"));
  // Without a table distance: no metres.
  const MotionPlan px = plan_motion(seq, {128, 128}, object);
  EXPECT_EQ(px.metric.dims, 0);
  EXPECT_TRUE(plan_json(px)["camera"]["table_distance_m"].is_null());
}

TEST(MotionPlan, AStillEpisodeIsAnError) {
  testing::SceneSpec spec;
  spec.frames = 1;
  const testing::Scene s = testing::make_scene(spec);
  FrameSequence seq;
  seq.frames.assign(10, s.frames[0]);
  seq.fps = 10;
  try {
    plan_motion(seq, {128, 128}, {10, 10});
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no moving object"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace episodic::robot

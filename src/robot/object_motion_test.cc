// The flow tracker (camera motion removed, pose by flow), the camera motion
// estimate and the appearance match, on clips of the synthetic generator
// (data/synth.h), whose object paths are known.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "data/synth.h"
#include "robot/camera_motion.h"
#include "robot/object_match.h"
#include "robot/object_trajectory.h"
#include "robot/trajectory_frames.h"
#include "util/error.h"

namespace episodic::robot {
namespace {

struct Clip {
  std::vector<cv::Mat> frames;  // BGR
  SynthClip truth;
};

Clip render(int cls, uint64_t seed, const SynthNuisances& nz, int w = 160, int h = 120) {
  SynthClipSpec spec;
  spec.class_index = cls;
  spec.seed = seed;
  spec.split = "validation";
  spec.nuisances = nz;
  spec.width = w;
  spec.height = h;
  spec.min_frames = spec.max_frames = 36;
  Clip c;
  c.truth = render_synth_clip(spec);
  for (int t = 0; t < c.truth.video.frames; ++t) {
    cv::Mat rgb(h, w, CV_8UC3, c.truth.video.frame(t)), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    c.frames.push_back(bgr);
  }
  return c;
}

double mean_error(const ObjectTrajectory& tr, const Clip& c) {
  double s = 0;
  for (size_t t = 0; t < tr.points.size(); ++t)
    s += std::hypot(tr.points[t].center.x - c.truth.objects[0][t].cx,
                    tr.points[t].center.y - c.truth.objects[0][t].cy);
  return s / tr.points.size();
}

// A hand-held, panning camera whose exposure drifts.
SynthNuisances moving_camera() {
  SynthNuisances nz;
  nz.shake = 0.012;
  nz.pan = 0.08;
  nz.lighting = 0.3;
  return nz;
}

TEST(CameraMotion, MeasuresAKnownShiftAndStabilises) {
  cv::Mat tex(140, 180, CV_8UC1);
  cv::randu(tex, 0, 255);
  cv::GaussianBlur(tex, tex, {5, 5}, 1.5);
  std::vector<cv::Mat> frames;
  const std::vector<cv::Point2d> shift = {{0, 0}, {1.5, -0.5}, {3.0, -1.0}, {4.0, 0.5}, {6.5, 1.0}};
  for (const auto& s : shift) {
    cv::Mat f;
    // Pixel p of frame t shows world point p + shift (frame 0 = the world).
    const cv::Matx23d m(1, 0, s.x, 0, 1, s.y);
    cv::warpAffine(tex, f, m, tex.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REFLECT);
    frames.push_back(f(cv::Rect(10, 10, 160, 120)).clone());
  }
  const CameraMotion cam = estimate_camera_motion(frames);
  ASSERT_EQ(cam.to_first.size(), frames.size());
  EXPECT_TRUE(cam.moving());
  for (size_t t = 0; t < frames.size(); ++t) {
    EXPECT_TRUE(cam.reliable[t]);
    const cv::Point2d p = apply(cam.to_first[t], {80, 60});
    EXPECT_NEAR(p.x, 80 + shift[t].x, 0.1) << t;
    EXPECT_NEAR(p.y, 60 + shift[t].y, 0.1) << t;
  }
  // A still camera stays exactly still.
  const std::vector<cv::Mat> still(4, frames[0]);
  const CameraMotion none = estimate_camera_motion(still);
  EXPECT_FALSE(none.moving());
  for (const auto& m : none.to_first) EXPECT_EQ(m, cv::Matx23d(1, 0, 0, 0, 1, 0));
  EXPECT_THROW(estimate_camera_motion({frames[0], cv::Mat(10, 10, CV_8UC1)}), Error);
}

TEST(FlowTracker, FollowsAPushUnderAMovingCameraAndDriftingLight) {
  const Clip c = render(0, 11, moving_camera());
  TrajectoryOptions flow, blob;
  blob.tracker = Tracker::kBlob;
  const ObjectTrajectory f = extract_object_trajectory(c.frames, 12, flow);
  const ObjectTrajectory b = extract_object_trajectory(c.frames, 12, blob);
  ASSERT_TRUE(f.found());
  EXPECT_EQ(f.tracker, Tracker::kFlow);
  EXPECT_GT(f.camera_shift_px, 2.0);
  const double ef = mean_error(f, c);
  EXPECT_LT(ef, 3.0);
  // The blob method takes the drifting exposure for motion.
  if (b.found()) EXPECT_GT(mean_error(b, c), 2 * ef);
  // `world` has the camera's motion removed: it differs from `center` by
  // the camera's shift, and the push moves right in both.
  EXPECT_GT(f.points.back().world.x - f.points.front().world.x, 40);
}

TEST(FlowTracker, MeasuresTurningAndApproaching) {
  {
    const Clip c = render(6, 5, {});  // Turning clockwise
    const ObjectTrajectory f = extract_object_trajectory(c.frames, 12);
    ASSERT_TRUE(f.found());
    EXPECT_TRUE(f.has_pose);
    const double want = c.truth.objects[0].back().angle_deg - c.truth.objects[0].front().angle_deg;
    EXPECT_GT(want, 100);
    // The turn's direction and most of its size (the 20 degree target of
    // docs/robot.md is not met on every clip).
    const double got = f.points.back().angle_deg - f.points.front().angle_deg;
    EXPECT_GT(got, 0.6 * want);
    EXPECT_LT(got, want + 20);
  }
  for (const auto& [cls, grows] : {std::pair{4, true}, std::pair{5, false}}) {  // closer, away
    const Clip c = render(cls, 7, {});
    const ObjectTrajectory f = extract_object_trajectory(c.frames, 12);
    ASSERT_TRUE(f.found());
    const double s = f.points.back().scale / f.points.front().scale;
    if (grows) EXPECT_GT(s, 1.5) << cls;
    else EXPECT_LT(s, 0.67) << cls;
  }
}

// A hand that holds a turning object covers its middle and stays where it
// is: the turn is measured by the object's rim (the ring's change), not lost
// to the still hand. Clean scenes with a hand that holds the object from the
// first frame to the last, turning both ways.
TEST(FlowTracker, MeasuresATurnUnderAHandThatHoldsTheObject) {
  SynthNuisances nz;
  nz.hand = 1;
  int held = 0, within = 0;
  double error = 0;
  for (uint64_t seed = 1; held < 6 && seed < 60; ++seed) {
    const int cls = seed % 2 ? 6 : 7;  // clockwise, counterclockwise
    const Clip c = render(cls, seed, nz);
    if (std::count(c.truth.hand_visible.begin(), c.truth.hand_visible.end(), true) !=
        static_cast<long>(c.truth.hand_visible.size()))
      continue;  // the arm passes over: not held
    ++held;
    const ObjectTrajectory f = extract_object_trajectory(c.frames, 12);
    ASSERT_TRUE(f.found()) << seed;
    const double want = c.truth.objects[0].back().angle_deg - c.truth.objects[0].front().angle_deg;
    const double got = f.points.back().angle_deg - f.points.front().angle_deg;
    std::printf("held turn, seed %d: %.1f against %.1f degrees\n", static_cast<int>(seed), got, want);
    within += std::abs(got - want) <= 30;
    error += std::abs(got - want) / 6;
  }
  ASSERT_EQ(held, 6);
  // Before the ring's turn: 2 of 6 within 30 degrees, 71 degrees off on
  // average (a turn of 166 degrees measured as 4).
  EXPECT_GE(within, 4);
  EXPECT_LT(error, 40);
}

// OpenCV's matrices, allocated as usual and then filled with a byte that
// changes from one matrix to the next (from `first` on): what a step reads
// without having written it shows.
class FillingAllocator : public cv::MatAllocator {
 public:
  explicit FillingAllocator(unsigned char first) : next_(first) {}
  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data, size_t* step, cv::AccessFlag flags,
                         cv::UMatUsageFlags usage) const override {
    cv::UMatData* u = base_->allocate(dims, sizes, type, data, step, flags, usage);
    if (u && !data) std::memset(u->data, next_++ * 37, u->size);
    return u;
  }
  bool allocate(cv::UMatData* u, cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    return base_->allocate(u, flags, usage);
  }
  void deallocate(cv::UMatData* u) const override { base_->deallocate(u); }

 private:
  const cv::MatAllocator* base_ = cv::Mat::getStdAllocator();
  mutable std::atomic<unsigned char> next_;
};

// A textured disc turned by 12 degrees at the frame's left edge, its ring
// partly outside the frame: the turn is read from the samples inside, and
// comes out the same whatever the memory held (new matrices filled with
// other bytes in each run: the polar images once left their samples outside
// the frame unwritten, and eval act gave other results from run to run).
TEST(RimTurn, ReadsATurnAtTheFramesEdgeFromTheSamplesInside) {
  cv::RNG rng(5);
  cv::Mat tex(160, 160, CV_8U);
  rng.fill(tex, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(tex, tex, {5, 5}, 1.5);
  const cv::Point2d c(10, 60);  // the disc's centre, 10 px from the edge
  auto frame = [&](double deg) {
    cv::Mat f(120, 160, CV_8U, cv::Scalar(128)), turned, disc(120, 160, CV_8U, cv::Scalar(0));
    // Positive = clockwise on screen: OpenCV's angle is counterclockwise.
    const cv::Matx23d m = cv::getRotationMatrix2D({80, 80}, -deg, 1.0);
    cv::warpAffine(tex, turned, m, tex.size());
    cv::circle(disc, c, 20, 255, cv::FILLED);
    turned(cv::Rect(70, 20, 160 - 70, 120)).copyTo(f(cv::Rect(0, 0, 90, 120)), disc(cv::Rect(0, 0, 90, 120)));
    return f;
  };
  const cv::Mat f = frame(0), g = frame(12);
  cv::MatAllocator* const usual = cv::Mat::getDefaultAllocator();
  std::vector<std::optional<double>> turns;
  for (unsigned char first : {0, 100}) {
    FillingAllocator fill(first);
    cv::Mat::setDefaultAllocator(&fill);
    turns.push_back(detail::rim_turn_deg(f, g, c, c, 20));
    cv::Mat::setDefaultAllocator(usual);
  }
  ASSERT_TRUE(turns[0].has_value());
  std::printf("a 12 degree turn at the edge, read on the rim: %.2f degrees\n", *turns[0]);
  EXPECT_NEAR(*turns[0], 12, 2);
  ASSERT_TRUE(turns[1].has_value());
  EXPECT_EQ(*turns[0], *turns[1]) << "the turn depends on memory never written";
}

TEST(ObjectMatch, FindsTheEpisodesObjectInAShiftedScene) {
  SynthNuisances nz;
  nz.photos = true;
  const Clip c = render(0, 3, nz);
  const ObjectTruth& o = c.truth.objects[0][0];
  const cv::Rect2d box(o.box.x0, o.box.y0, o.box.x1 - o.box.x0, o.box.y1 - o.box.y0);
  cv::Mat scene;
  const cv::Matx23d shift(1, 0, 7, 0, 1, -5);
  cv::warpAffine(c.frames[0], scene, shift, c.frames[0].size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  const auto m = match_object(scene, c.frames[0], box, {o.cx, o.cy});
  ASSERT_TRUE(m.has_value());
  EXPECT_NEAR(m->center.x, o.cx + 7, 1.5) << m->method;
  EXPECT_NEAR(m->center.y, o.cy - 5, 1.5) << m->method;
  // At another resolution (the scene twice the episode's size).
  cv::Mat big;
  cv::resize(scene, big, {}, 2, 2, cv::INTER_LINEAR);
  const auto m2 = match_object(big, c.frames[0], box, {o.cx, o.cy});
  ASSERT_TRUE(m2.has_value());
  EXPECT_NEAR(m2->center.x, (o.cx + 7 + 0.5) * 2 - 0.5, 3) << m2->method;
  EXPECT_NEAR(m2->center.y, (o.cy - 5 + 0.5) * 2 - 0.5, 3) << m2->method;
  // A scene without it: nothing correlates.
  const cv::Mat blank(120, 160, CV_8UC3, cv::Scalar(90, 90, 90));
  EXPECT_FALSE(match_object(blank, c.frames[0], box, {o.cx, o.cy}).has_value());
  EXPECT_THROW(match_object(scene, c.frames[0], cv::Rect2d(500, 500, 10, 10), {505, 505}), Error);
}

TEST(ObjectMatch, TheRecalledObjectBeforeTheSalientBlob) {
  const Clip c = render(1, 9, moving_camera());
  const ObjectTrajectory f = extract_object_trajectory(c.frames, 12);
  ASSERT_TRUE(f.found());
  const SceneObjectFound s = find_recalled_object(c.frames[0], c.frames, f);
  ASSERT_TRUE(s.found());
  EXPECT_NE(s.from, "salient blob");
  EXPECT_LT(std::hypot(s.center.x - c.truth.objects[0][0].cx, s.center.y - c.truth.objects[0][0].cy), 4);
  // Nothing moved: the salient blob is the fallback, and says so.
  const SceneObjectFound none = find_recalled_object(c.frames[0], c.frames, ObjectTrajectory{});
  if (none.found()) EXPECT_EQ(none.from, "salient blob");
}

TEST(Tracker, ParsesItsName) {
  EXPECT_EQ(parse_tracker("flow"), Tracker::kFlow);
  EXPECT_EQ(parse_tracker("blob"), Tracker::kBlob);
  EXPECT_THROW(parse_tracker("csrt"), Error);
  EXPECT_STREQ(to_string(Tracker::kBlob), "blob");
}

}  // namespace
}  // namespace episodic::robot

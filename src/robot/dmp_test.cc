#include "robot/dmp.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "util/error.h"

namespace episodic::robot {
namespace {

double min_jerk(double s) { return s * s * s * (10 - 15 * s + 6 * s * s); }

// A 2-D push-like motion over `tau` seconds at `hz`: x goes 10 -> 70 with a
// small wiggle, y rises by 25 and comes back (start == goal in y).
TimedPath demo_path(double tau = 1.5, double hz = 100) {
  TimedPath p;
  p.dims = 2;
  const int n = static_cast<int>(std::lround(tau * hz));
  for (int k = 0; k <= n; ++k) {
    const double s = static_cast<double>(k) / n;
    const double x = 10 + 60 * min_jerk(s) + 4 * std::sin(2 * M_PI * s) * std::sin(M_PI * s);
    const double y = 40 - 25 * std::pow(std::sin(M_PI * s), 2);
    p.push(tau * s, {x, y});
  }
  return p;
}

double range_of(const TimedPath& p) {
  double r = 0;
  for (int d = 0; d < p.dims; ++d) {
    double lo = 1e300, hi = -1e300;
    for (int k = 0; k < p.size(); ++k) {
      lo = std::min(lo, p.at(k, d));
      hi = std::max(hi, p.at(k, d));
    }
    r = std::max(r, hi - lo);
  }
  return r;
}

TEST(Dmp, ReproducesItsDemonstration) {
  const TimedPath demo = demo_path();
  const Dmp dmp = Dmp::learn(demo);
  EXPECT_EQ(dmp.dims(), 2);
  EXPECT_NEAR(dmp.duration(), 1.5, 1e-12);
  EXPECT_NEAR(std::exp(-dmp.alpha_x()), 0.01, 1e-12);  // x(tau) = 0.01
  EXPECT_TRUE(dmp.scaled(0));
  EXPECT_FALSE(dmp.scaled(1));  // y returns to its start
  const TimedPath out = dmp.rollout();
  ASSERT_EQ(out.size(), demo.size());
  EXPECT_NEAR(out.t.back(), 1.5, 1e-9);
  const double e = rmse(out, demo), r = range_of(demo);
  std::printf("  reproduction RMSE %.4f (%.3f %% of range %.1f)\n", e, 100 * e / r, r);
  EXPECT_LT(e, 0.01 * r);
  EXPECT_NEAR(out.at(0, 0), 10, 1e-12);
  EXPECT_NEAR(out.at(0, 1), 40, 1e-12);
}

TEST(Dmp, ReachesANewGoalWithTheSameShape) {
  const TimedPath demo = demo_path();
  const Dmp dmp = Dmp::learn(demo);
  const TimedPath base = dmp.rollout();
  RolloutOptions r;
  r.start = {-20, 5};
  r.goal = {100, 5};  // x displacement 120 instead of 60
  const TimedPath out = dmp.rollout(r);
  // Converges to the goal when left to run past tau.
  r.end_time = 3 * dmp.duration();
  const TimedPath settled = dmp.rollout(r);
  EXPECT_NEAR(settled.at(settled.size() - 1, 0), 100, 0.01 * 120);
  EXPECT_NEAR(settled.at(settled.size() - 1, 1), 5, 0.01 * 120);
  // At tau it is already close to the goal.
  EXPECT_NEAR(out.at(out.size() - 1, 0), 100, 0.02 * 120);
  // The system is linear in (y - y0, g - y0): a scaled dimension's path is
  // the reproduction's scaled by the ratio of displacements, and an unscaled
  // one is the reproduction shifted by the change of start.
  ASSERT_EQ(out.size(), base.size());
  const double k = 120.0 / 60.0;
  double worst_x = 0, worst_y = 0;
  for (int i = 0; i < out.size(); ++i) {
    worst_x = std::max(worst_x, std::abs((out.at(i, 0) + 20) - k * (base.at(i, 0) - 10)));
    worst_y = std::max(worst_y, std::abs((out.at(i, 1) - 5) - (base.at(i, 1) - 40)));
  }
  EXPECT_LT(worst_x, 1e-9);
  EXPECT_LT(worst_y, 1e-9);
}

TEST(Dmp, ScalesInTime) {
  const TimedPath demo = demo_path();
  const Dmp dmp = Dmp::learn(demo);
  const TimedPath base = dmp.rollout();
  RolloutOptions r;
  r.duration = 2 * dmp.duration();
  r.dt = 0.005;
  const TimedPath slow = dmp.rollout(r);
  EXPECT_NEAR(slow.t.back(), 3.0, 1e-9);
  EXPECT_EQ(slow.size(), 601);
  // y_slow(t) = y(t / 2): compare on the slow path's times mapped back.
  TimedPath mapped = slow;
  for (double& t : mapped.t) t /= 2;
  const double e = rmse(mapped, base);
  EXPECT_LT(e, 1e-3 * range_of(demo)) << e;
  // And the slow path reproduces the (time-stretched) demonstration.
  EXPECT_LT(rmse(mapped, demo), 0.01 * range_of(demo));
  // Faster too.
  r.duration = 0.5 * dmp.duration();
  r.dt = 0.0;  // default: the demo's spacing scaled with the duration
  const TimedPath fast = dmp.rollout(r);
  EXPECT_EQ(fast.size(), demo.size());
  TimedPath fast_mapped = fast;
  for (double& t : fast_mapped.t) t *= 2;
  EXPECT_LT(rmse(fast_mapped, demo), 0.01 * range_of(demo));
}

TEST(Dmp, WorksInThreeDimensionsAndOnIrregularSamples) {
  TimedPath p;
  p.dims = 3;
  double t = 0;
  for (int k = 0; k <= 80; ++k) {
    const double s = min_jerk(std::min(1.0, t / 1.2));
    p.push(t, {0.3 * s, -0.1 * s, 0.8 + 0.2 * std::sin(M_PI * s)});  // metres, z lifts
    t += (k % 2 ? 0.012 : 0.018);
  }
  const Dmp dmp = Dmp::learn(p);
  RolloutOptions r;
  r.dt = 0.005;
  const TimedPath out = dmp.rollout(r);
  EXPECT_LT(rmse(out, p), 0.01 * 0.3);
}

TEST(Dmp, RejectsBadInput) {
  TimedPath two;
  two.dims = 1;
  two.push(0, {0});
  two.push(1, {1});
  EXPECT_THROW(Dmp::learn(two), Error);
  TimedPath back;
  back.dims = 1;
  back.push(0, {0});
  back.push(1, {1});
  back.push(0.5, {2});
  EXPECT_THROW(Dmp::learn(back), Error);
  TimedPath nan = demo_path();
  nan.at(3, 1) = std::nan("");
  EXPECT_THROW(Dmp::learn(nan), Error);
  DmpOptions o;
  o.x_end = 1.5;
  EXPECT_THROW(Dmp::learn(demo_path(), o), Error);
  const Dmp dmp = Dmp::learn(demo_path());
  RolloutOptions r;
  r.start = {1, 2, 3};
  EXPECT_THROW(dmp.rollout(r), Error);
  EXPECT_THROW(rmse(two, demo_path()), Error);
}

}  // namespace
}  // namespace episodic::robot

#include "robot/dmp.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "util/error.h"
#include "testing/python.h"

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

// An independent NumPy implementation of the same equations (learning and a
// semi-implicit Euler rollout), run on the same demonstration.
const char* kReference = R"PY(
import sys, numpy as np
d = np.loadtxt(sys.stdin)
t, Y = d[:, 0], d[:, 1:]
N, az, bz = 40, 25.0, 25.0 / 4
tau = t[-1] - t[0]; s = t - t[0]
ax = -np.log(0.01)
c = np.exp(-ax * np.arange(N) / (N - 1))
h = 1.0 / np.diff(c) ** 2; h = np.append(h, h[-1])
x = np.exp(-ax * s / tau)
psi = np.exp(-h[None, :] * (x[:, None] - c[None, :]) ** 2)       # [T, N]
W, scaled = [], []
for y in Y.T:
    yd = np.gradient(y, s); ydd = np.gradient(yd, s)
    g, y0 = y[-1], y[0]
    rng = y.max() - y.min()
    sc = rng > 0 and abs(g - y0) > 0.02 * rng
    amp = (g - y0) if sc else 1.0
    f = tau ** 2 * ydd - az * (bz * (g - y) - tau * yd)
    S = x * amp
    W.append((psi * (S * f)[:, None]).sum(0) / (psi * (S * S)[:, None]).sum(0)); scaled.append(sc)
W = np.array(W)
# rollout with a new start/goal, tau' = 1.2 tau, outputs every 0.01 s
y0n, gn = np.array([5.0, 30.0]), np.array([95.0, 30.0]); taun = 1.2 * tau
steps_per = int(np.ceil(0.01 / (taun / 2000)))
hh = 0.01 / steps_per
y, z, xx = y0n.copy(), np.zeros(2), 1.0
out = [y.copy()]
n = int(np.floor(taun / 0.01 + 1e-9))
for k in range(n):
    for _ in range(steps_per):
        p = np.exp(-h * (xx - c) ** 2)
        for dd in range(2):
            a = (gn[dd] - y0n[dd]) if scaled[dd] else 1.0
            fo = (p @ W[dd]) / p.sum() * xx * a
            z[dd] += (az * (bz * (gn[dd] - y[dd]) - z[dd]) + fo) / taun * hh
            y[dd] += z[dd] / taun * hh
        xx += -ax * xx / taun * hh
    out.append(y.copy())
print(" ".join("%.17g" % v for v in W.ravel()))
print(" ".join("%.17g" % v for v in np.array(out).ravel()))
)PY";

TEST(Dmp, MatchesANumpyReference) {
  const auto py = episodic::testing::find_python({"numpy"});
  ASSERT_TRUE(py)
      << "no Python with NumPy (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-numpy";
  const TimedPath demo = demo_path();
  std::string input;
  char buf[128];
  for (int k = 0; k < demo.size(); ++k) {
    std::snprintf(buf, sizeof buf, "%.17g %.17g %.17g\n", demo.t[k], demo.at(k, 0), demo.at(k, 1));
    input += buf;
  }
  char tmpl[] = "/tmp/episodic_dmp_ref_XXXXXX";
  const int fd = mkstemp(tmpl);
  ASSERT_GE(fd, 0);
  FILE* f = fdopen(fd, "w");
  std::fputs(kReference, f);
  std::fclose(f);
  const std::string cmd = *py + " " + tmpl;
  FILE* p = popen(("printf '%s' '" + input + "' | " + cmd).c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  for (size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
  const int rc = pclose(p);
  std::remove(tmpl);
  ASSERT_EQ(rc, 0) << out;
  std::istringstream lines(out);
  std::string wline, rline;
  std::getline(lines, wline);
  std::getline(lines, rline);
  std::istringstream ws(wline), rs(rline);
  std::vector<double> w, r;
  for (double v; ws >> v;) w.push_back(v);
  for (double v; rs >> v;) r.push_back(v);

  const Dmp dmp = Dmp::learn(demo);
  ASSERT_EQ(w.size(), 80u);
  for (int d = 0; d < 2; ++d)
    for (int i = 0; i < 40; ++i)
      EXPECT_NEAR(dmp.weights(d)[i], w[d * 40 + i], 1e-7 * (1 + std::abs(w[d * 40 + i]))) << d << " " << i;
  RolloutOptions ro;
  ro.start = {5, 30};
  ro.goal = {95, 30};
  ro.duration = 1.2 * dmp.duration();
  ro.dt = 0.01;
  const TimedPath out_cpp = dmp.rollout(ro);
  ASSERT_EQ(r.size(), static_cast<size_t>(out_cpp.size()) * 2);
  for (int k = 0; k < out_cpp.size(); ++k)
    for (int d = 0; d < 2; ++d) EXPECT_NEAR(out_cpp.at(k, d), r[2 * k + d], 1e-6) << k;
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

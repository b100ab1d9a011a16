// episodic/robot/dmp.h — discrete dynamic movement primitives (Ijspeert,
// Nakanishi, Schaal 2002): learn a motion from one demonstration, replay it
// with a new start, goal and duration.
//
// Usage:
//   episodic::robot::TimedPath demo = ...;            // t [T], y [T, D]
//   auto dmp = episodic::robot::Dmp::learn(demo);      // DmpOptions{} defaults
//   episodic::robot::RolloutOptions r;
//   r.start = {10, 20};  r.goal = {60, 15};            // new start and goal
//   r.duration = 2.0;    r.dt = 0.01;                  // slower, finer
//   episodic::robot::TimedPath path = dmp.rollout(r);
//
// The equations (one canonical system, one transformation system per
// dimension d, time constant tau = the demonstration's duration):
//   tau * dz = alpha_z * (beta_z * (g - y) - z) + f(x)
//   tau * dy = z
//   tau * dx = -alpha_x * x,          x(0) = 1
//   f(x)     = (sum_i psi_i(x) w_i / sum_i psi_i(x)) * x * (g - y0)
//   psi_i(x) = exp(-h_i * (x - c_i)^2)
// with centres c_i spaced evenly in time (c_i = exp(-alpha_x * i/(N-1))) and
// widths h_i = width_scale / (c_{i+1} - c_i)^2. alpha_x = -ln(x_end), so the
// phase has decayed to x_end at the end of the demonstration. The weights
// come from locally weighted regression of the forcing term the demonstration
// needs, f_target = tau^2 ydd - alpha_z (beta_z (g - y) - tau yd), with
// velocities and accelerations by finite differences on the sample times.
//
// Where a dimension barely moves from start to goal (|g - y0| below
// `min_displacement` x its range, e.g. an object lifted and put back), the
// factor (g - y0) would make the forcing term vanish; such a dimension is
// learnt with the factor 1 instead (its shape is kept as is, not scaled by a
// new displacement). `scaled(d)` reports which.
//
// Thread-safety: a learnt Dmp is immutable; rollout() is const and may run
// concurrently.
#pragma once

#include <string>
#include <vector>

namespace episodic::robot {

/// A trajectory sampled at times t: y is [T, D] row-major (y[k*D + d]).
struct TimedPath {
  int dims = 0;           ///< D
  std::vector<double> t;  ///< [T] seconds, strictly increasing
  std::vector<double> y;  ///< [T, D]

  int size() const { return static_cast<int>(t.size()); }
  double at(int k, int d) const { return y[static_cast<size_t>(k) * dims + d]; }
  double& at(int k, int d) { return y[static_cast<size_t>(k) * dims + d]; }
  /// Adds a sample; `point` must have `dims` values.
  void push(double time, const std::vector<double>& point);
};

/// Hyper-parameters of a DMP.
struct DmpOptions {
  /// Gaussian basis functions per dimension; more follow finer detail.
  int basis_functions = 40;
  /// Spring constant of the transformation system.
  double alpha_z = 25.0;
  /// Damping; alpha_z / 4 makes the system critically damped.
  double beta_z = 25.0 / 4.0;
  /// Value of the phase x at the end of the demonstration (sets alpha_x).
  double x_end = 0.01;
  /// Basis widths relative to the spacing of their centres (larger = narrower).
  double width_scale = 1.0;
  /// Below this fraction of a dimension's range, |g - y0| is treated as zero
  /// (the forcing term is then not scaled by g - y0).
  double min_displacement = 0.02;
};

/// How a rollout is made. Empty start/goal and non-positive times take the
/// demonstration's.
struct RolloutOptions {
  std::vector<double> start;  ///< y0, size D (or empty)
  std::vector<double> goal;   ///< g, size D (or empty)
  double duration = 0.0;      ///< tau, seconds
  double dt = 0.0;            ///< output sample spacing, seconds (default: the demo's mean spacing)
  /// Integrate until this time (>= 0; default = duration): past tau the
  /// system settles at the goal.
  double end_time = 0.0;
  /// Largest integration step as a fraction of tau (Euler steps are sub-divided).
  double max_step_frac = 1.0 / 2000.0;
};

class Dmp {
 public:
  /// Learns from one demonstration (>= 3 samples, times strictly increasing,
  /// finite values). Throws episodic::Error for a demonstration that breaks
  /// this or for invalid options.
  static Dmp learn(const TimedPath& demo, const DmpOptions& opt = {});

  /// Integrates the DMP from `start` (at rest) towards `goal` with time
  /// constant `duration`; samples at 0, dt, 2 dt, ... and at end_time itself.
  /// Returns [T, D]. Throws episodic::Error for sizes that do not match D or
  /// non-positive times.
  TimedPath rollout(const RolloutOptions& opt = {}) const;

  int dims() const { return dims_; }
  /// The demonstration's duration (tau), start and goal (last sample).
  double duration() const { return tau_; }
  const std::vector<double>& start() const { return y0_; }
  const std::vector<double>& goal() const { return g_; }
  double mean_dt() const { return mean_dt_; }
  double alpha_x() const { return alpha_x_; }
  /// Weights of dimension d, size basis_functions.
  const std::vector<double>& weights(int d) const { return w_[d]; }
  /// True when dimension d's forcing term is scaled by (g - y0).
  bool scaled(int d) const { return scaled_[d] != 0; }
  const DmpOptions& options() const { return opt_; }

  /// The forcing term of dimension d at phase x for the displacement
  /// (g - y0) = `amplitude` (ignored for an unscaled dimension).
  double forcing(int d, double x, double amplitude) const;

 private:
  DmpOptions opt_;
  int dims_ = 0;
  double tau_ = 0, alpha_x_ = 0, mean_dt_ = 0;
  std::vector<double> y0_, g_;
  std::vector<double> c_, h_;           // basis centres and widths
  std::vector<std::vector<double>> w_;  // [D][N]
  std::vector<char> scaled_;            // [D]
};

/// Root-mean-square distance between two paths of one dimension count,
/// comparing `b` linearly interpolated at `a`'s times (times of `a` outside
/// `b`'s span use b's first/last sample). Throws for mismatched dims.
double rmse(const TimedPath& a, const TimedPath& b);

}  // namespace episodic::robot

#include "robot/dmp.h"

#include <algorithm>
#include <cmath>

#include "util/error.h"

namespace episodic::robot {

void TimedPath::push(double time, const std::vector<double>& point) {
  EPISODIC_CHECK(static_cast<int>(point.size()) == dims,
                 "point has " << point.size() << " values, path has " << dims << " dims");
  t.push_back(time);
  y.insert(y.end(), point.begin(), point.end());
}

namespace {

// First derivative of v at non-uniform times t (second-order accurate
// central differences inside, one-sided at the ends, as numpy.gradient).
std::vector<double> gradient(const std::vector<double>& v, const std::vector<double>& t) {
  const size_t n = v.size();
  std::vector<double> d(n, 0.0);
  if (n < 2) return d;
  d[0] = (v[1] - v[0]) / (t[1] - t[0]);
  d[n - 1] = (v[n - 1] - v[n - 2]) / (t[n - 1] - t[n - 2]);
  for (size_t k = 1; k + 1 < n; ++k) {
    const double h1 = t[k] - t[k - 1], h2 = t[k + 1] - t[k];
    d[k] = (h1 * h1 * v[k + 1] - h2 * h2 * v[k - 1] + (h2 * h2 - h1 * h1) * v[k]) / (h1 * h2 * (h1 + h2));
  }
  return d;
}

}  // namespace

Dmp Dmp::learn(const TimedPath& demo, const DmpOptions& opt) {
  if (opt.basis_functions < 2)
    throw Error("DMP: basis_functions must be >= 2, got " + std::to_string(opt.basis_functions));
  if (!(opt.alpha_z > 0) || !(opt.beta_z > 0)) throw Error("DMP: alpha_z and beta_z must be > 0");
  if (!(opt.x_end > 0 && opt.x_end < 1))
    throw Error("DMP: x_end must be in (0, 1), got " + std::to_string(opt.x_end));
  if (!(opt.width_scale > 0)) throw Error("DMP: width_scale must be > 0");
  const int T = demo.size(), D = demo.dims;
  if (D < 1) throw Error("DMP demonstration: dims must be >= 1, got " + std::to_string(D));
  if (T < 3) throw Error("DMP demonstration: needs at least 3 samples, got " + std::to_string(T));
  if (demo.y.size() != static_cast<size_t>(T) * D)
    throw Error("DMP demonstration: " + std::to_string(demo.y.size()) + " values for " + std::to_string(T) +
                " samples x " + std::to_string(D) + " dims");
  for (int k = 0; k < T; ++k) {
    if (!std::isfinite(demo.t[k]) || (k > 0 && !(demo.t[k] > demo.t[k - 1])))
      throw Error("DMP demonstration: times must be finite and strictly increasing (sample " +
                  std::to_string(k) + ")");
    for (int d = 0; d < D; ++d)
      if (!std::isfinite(demo.at(k, d)))
        throw Error("DMP demonstration: sample " + std::to_string(k) + " dim " + std::to_string(d) +
                    " is not finite");
  }

  Dmp m;
  m.opt_ = opt;
  m.dims_ = D;
  m.tau_ = demo.t.back() - demo.t.front();
  m.mean_dt_ = m.tau_ / (T - 1);
  m.alpha_x_ = -std::log(opt.x_end);
  const int N = opt.basis_functions;
  m.c_.resize(N);
  m.h_.resize(N);
  for (int i = 0; i < N; ++i) m.c_[i] = std::exp(-m.alpha_x_ * static_cast<double>(i) / (N - 1));
  for (int i = 0; i + 1 < N; ++i) m.h_[i] = opt.width_scale / std::pow(m.c_[i + 1] - m.c_[i], 2);
  m.h_[N - 1] = m.h_[N - 2];

  std::vector<double> s(T), x(T);
  for (int k = 0; k < T; ++k) {
    s[k] = demo.t[k] - demo.t.front();
    x[k] = std::exp(-m.alpha_x_ * s[k] / m.tau_);
  }
  m.y0_.resize(D);
  m.g_.resize(D);
  m.w_.assign(D, std::vector<double>(N, 0.0));
  m.scaled_.assign(D, 0);
  const double tau = m.tau_;
  for (int d = 0; d < D; ++d) {
    std::vector<double> y(T);
    for (int k = 0; k < T; ++k) y[k] = demo.at(k, d);
    const std::vector<double> yd = gradient(y, s);
    const std::vector<double> ydd = gradient(yd, s);
    const double y0 = y.front(), g = y.back();
    m.y0_[d] = y0;
    m.g_[d] = g;
    const auto [lo, hi] = std::minmax_element(y.begin(), y.end());
    const double range = *hi - *lo;
    const bool scaled = range > 0 && std::abs(g - y0) > opt.min_displacement * range;
    m.scaled_[d] = scaled ? 1 : 0;
    const double amp = scaled ? g - y0 : 1.0;
    // Locally weighted regression, one weight per basis function:
    // w_i = sum_k psi_i s_k f_k / sum_k psi_i s_k^2 with s_k = x_k * amp.
    for (int i = 0; i < N; ++i) {
      double num = 0, den = 0;
      for (int k = 0; k < T; ++k) {
        const double f = tau * tau * ydd[k] - opt.alpha_z * (opt.beta_z * (g - y[k]) - tau * yd[k]);
        const double psi = std::exp(-m.h_[i] * std::pow(x[k] - m.c_[i], 2));
        const double sk = x[k] * amp;
        num += psi * sk * f;
        den += psi * sk * sk;
      }
      m.w_[d][i] = den > 1e-300 ? num / den : 0.0;
    }
  }
  return m;
}

double Dmp::forcing(int d, double x, double amplitude) const {
  double num = 0, den = 0;
  for (size_t i = 0; i < c_.size(); ++i) {
    const double psi = std::exp(-h_[i] * (x - c_[i]) * (x - c_[i]));
    num += psi * w_[d][i];
    den += psi;
  }
  const double a = scaled_[d] ? amplitude : 1.0;
  return den > 1e-300 ? num / den * x * a : 0.0;
}

TimedPath Dmp::rollout(const RolloutOptions& ro) const {
  const std::vector<double> y0 = ro.start.empty() ? y0_ : ro.start;
  const std::vector<double> g = ro.goal.empty() ? g_ : ro.goal;
  if (static_cast<int>(y0.size()) != dims_ || static_cast<int>(g.size()) != dims_)
    throw Error("DMP rollout: start has " + std::to_string(y0.size()) + " and goal " +
                std::to_string(g.size()) + " values, the DMP has " + std::to_string(dims_) + " dims");
  const double tau = ro.duration > 0 ? ro.duration : tau_;
  const double dt = ro.dt > 0 ? ro.dt : mean_dt_ * tau / tau_;
  const double end = ro.end_time > 0 ? ro.end_time : tau;
  if (ro.duration < 0 || ro.dt < 0 || ro.end_time < 0 || !(ro.max_step_frac > 0))
    throw Error("DMP rollout: duration, dt and end_time must be >= 0 and max_step_frac > 0");
  const double max_h = ro.max_step_frac * tau;

  std::vector<double> y = y0, z(dims_, 0.0), amp(dims_);
  for (int d = 0; d < dims_; ++d) amp[d] = g[d] - y0[d];
  double x = 1.0, t = 0.0;
  TimedPath out;
  out.dims = dims_;
  out.push(0.0, y);
  auto advance_to = [&](double target) {
    const double span = target - t;
    if (span <= 0) return;
    const int steps = std::max(1, static_cast<int>(std::ceil(span / max_h)));
    const double h = span / steps;
    for (int s = 0; s < steps; ++s) {
      // Semi-implicit Euler: velocity first, then position with the new velocity.
      for (int d = 0; d < dims_; ++d) {
        const double f = forcing(d, x, amp[d]);
        const double dz = (opt_.alpha_z * (opt_.beta_z * (g[d] - y[d]) - z[d]) + f) / tau;
        z[d] += dz * h;
        y[d] += z[d] / tau * h;
      }
      x += -alpha_x_ * x / tau * h;
    }
    t = target;
  };
  const long long n = static_cast<long long>(std::floor(end / dt + 1e-9));
  for (long long k = 1; k <= n; ++k) {
    advance_to(k * dt);
    out.push(k * dt, y);
  }
  if (end - out.t.back() > 1e-9 * std::max(1.0, end)) {
    advance_to(end);
    out.push(end, y);
  }
  return out;
}

double rmse(const TimedPath& a, const TimedPath& b) {
  if (a.dims != b.dims || a.size() == 0 || b.size() == 0)
    throw Error("rmse: paths of " + std::to_string(a.dims) + " and " + std::to_string(b.dims) + " dims (" +
                std::to_string(a.size()) + " and " + std::to_string(b.size()) + " samples)");
  double se = 0;
  size_t j = 0;
  for (int k = 0; k < a.size(); ++k) {
    const double t = a.t[k];
    while (j + 1 < b.t.size() && b.t[j + 1] < t) ++j;
    for (int d = 0; d < a.dims; ++d) {
      double v;
      if (t <= b.t.front()) v = b.at(0, d);
      else if (t >= b.t.back()) v = b.at(b.size() - 1, d);
      else {
        const double u = (t - b.t[j]) / (b.t[j + 1] - b.t[j]);
        v = b.at(static_cast<int>(j), d) * (1 - u) + b.at(static_cast<int>(j) + 1, d) * u;
      }
      se += std::pow(a.at(k, d) - v, 2);
    }
  }
  return std::sqrt(se / (static_cast<double>(a.size()) * a.dims));
}

}  // namespace episodic::robot

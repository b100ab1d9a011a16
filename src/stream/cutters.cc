#include "stream/cutters.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "util/error.h"

namespace episodic {

WindowCutter::WindowCutter(double window_s, double stride_s, double origin_s)
    : window_(window_s), stride_(stride_s), origin_(origin_s) {
  if (!(window_s > 0) || !(stride_s > 0))
    throw Error("--window and --stride must be > 0 s, got " + std::to_string(window_s) + " and " +
                std::to_string(stride_s));
}

std::vector<Segment> WindowCutter::advance(double t) {
  std::vector<Segment> out;
  for (;;) {
    const double a = origin_ + static_cast<double>(next_) * stride_, b = a + window_;
    if (b > t + 1e-9) break;
    out.push_back({a, b});
    ++next_;
  }
  return out;
}

SurpriseCutter::SurpriseCutter(const SurpriseOptions& opt, double start_s) : opt_(opt), last_cut_(start_s) {
  if (!(opt.min_episode_s > 0) || !(opt.max_episode_s > 0) || opt.min_episode_s > opt.max_episode_s)
    throw Error("surprise cutting needs 0 < min episode length <= max episode length, got " +
                std::to_string(opt.min_episode_s) + " and " + std::to_string(opt.max_episode_s) + " s");
  if (opt.merge_s < 0 || !(opt.baseline_s > 0))
    throw Error("surprise cutting: merge and baseline must be >= 0 and > 0 s");
}

bool SurpriseCutter::is_peak(size_t i) const {
  const Sample& s = samples_[i];
  for (size_t j = i; j-- > 0 && samples_[j].t >= s.t - opt_.merge_s - 1e-9;)
    if (samples_[j].e >= s.e) return false;  // ties go to the earlier sample
  for (size_t j = i + 1; j < samples_.size() && samples_[j].t <= s.t + opt_.merge_s + 1e-9; ++j)
    if (samples_[j].e > s.e) return false;
  return true;
}

double SurpriseCutter::zscore(size_t i) const {
  const Sample& s = samples_[i];
  std::vector<double> base;
  for (size_t j = 0; j < samples_.size(); ++j)
    if (j != i && samples_[j].t >= s.t - opt_.baseline_s && samples_[j].t <= s.t + opt_.merge_s + 1e-9)
      base.push_back(samples_[j].e);
  if (static_cast<int>(base.size()) < opt_.min_baseline) return 0;
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  const double med = median(base);
  for (double& x : base) x = std::fabs(x - med);
  // A floor on the spread: a nearly constant signal (a still scene) does not
  // turn its noise into cuts.
  const double spread = std::max({1.4826 * median(base), 0.05 * std::fabs(med), 1e-12});
  return (s.e - med) / spread;
}

void SurpriseCutter::cut_at(double t, std::vector<Segment>& out) {
  out.push_back({last_cut_, t});
  cuts_.push_back(t);
  last_cut_ = t;
}

void SurpriseCutter::decide(double horizon, std::vector<Segment>& out, bool final_pass) {
  for (;;) {
    // A forced cut when the episode reached its longest length without a peak.
    const double limit = last_cut_ + opt_.max_episode_s;
    size_t i = decided_;
    bool cut = false;
    for (; i < samples_.size(); ++i) {
      const Sample& s = samples_[i];
      if (s.t > limit + 1e-9) break;
      if (!final_pass && s.t > horizon - opt_.merge_s + 1e-9) return;
      if (s.t - last_cut_ >= opt_.min_episode_s - 1e-9 && is_peak(i) && zscore(i) > opt_.threshold) {
        cut_at(s.t, out);
        decided_ = i + 1;
        cut = true;
        break;
      }
      decided_ = i + 1;
    }
    if (cut) continue;
    if (i < samples_.size() || (!final_pass && horizon >= limit)) {
      // Every sample up to the limit is decided without a peak: cut at the
      // most surprising one past the minimum length.
      size_t best = samples_.size();
      for (size_t j = 0; j < samples_.size(); ++j) {
        const Sample& s = samples_[j];
        if (s.t <= last_cut_ + opt_.min_episode_s - 1e-9 || s.t > limit + 1e-9) continue;
        if (best == samples_.size() || s.e > samples_[best].e) best = j;
      }
      const double t = best < samples_.size() ? samples_[best].t : limit;
      cut_at(t, out);
      decided_ = 0;
      while (decided_ < samples_.size() && samples_[decided_].t <= t + 1e-9) ++decided_;
      continue;
    }
    return;
  }
}

std::vector<Segment> SurpriseCutter::push(double t, double surprise) {
  std::vector<Segment> out;
  if (!std::isfinite(surprise)) surprise = 0;
  if (!samples_.empty() && t <= samples_.back().t) return out;  // out of order: ignored
  samples_.push_back({t, surprise});
  decide(t, out, false);
  // Forget what neither a baseline nor a peak test can reach any more.
  const double keep_from = std::min(last_cut_, t) - opt_.baseline_s - opt_.merge_s;
  while (!samples_.empty() && samples_.front().t < keep_from && decided_ > 0) {
    samples_.pop_front();
    --decided_;
  }
  return out;
}

std::vector<Segment> SurpriseCutter::finish(double end_s) {
  std::vector<Segment> out;
  decide(end_s, out, true);
  // The rest may still be longer than the longest episode.
  while (end_s - last_cut_ > opt_.max_episode_s + 1e-9) cut_at(last_cut_ + opt_.max_episode_s, out);
  if (end_s > last_cut_ + 1e-9) cut_at(end_s, out);
  if (!cuts_.empty() && cuts_.back() == end_s) cuts_.pop_back();  // the stream's end is no boundary
  return out;
}

}  // namespace episodic

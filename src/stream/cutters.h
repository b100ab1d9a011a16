// episodic/stream/cutters.h — where a long stream is cut into episodes.
//
// Usage (fixed windows):
//   episodic::WindowCutter w(3.0, 1.5);            // 3 s windows every 1.5 s
//   for (frame : stream) for (Segment s : w.advance(frame.t)) memorise(s);
//   for (Segment s : w.finish(stream_end_s)) memorise(s);
//
// Usage (surprise: event segmentation by prediction error, Aakur & Sarkar,
// CVPR 2019):
//   episodic::SurpriseCutter c({}, 0.0);
//   for (probe : probes) for (Segment s : c.push(probe.t, probe.error)) memorise(s);
//   for (Segment s : c.finish(stream_end_s)) memorise(s);
//
// Times are seconds on the stream's axis, pushed in increasing order.
// Both cutters are deterministic functions of their inputs and torch-free.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <vector>

namespace episodic {

/// An episode [start_s, end_s) of a stream.
struct Segment {
  double start_s = 0, end_s = 0;
};

/// Windows [origin + k·stride, origin + k·stride + window), k = 0, 1, ...
/// A window is complete when a frame at or after its end has been seen.
class WindowCutter {
 public:
  /// Throws Error unless window_s > 0 and 0 < stride_s.
  WindowCutter(double window_s, double stride_s, double origin_s = 0);
  /// The windows that end at or before t (each once, in order).
  std::vector<Segment> advance(double t);
  /// At the end of the stream (end_s = the last frame's time plus one frame):
  /// the windows that end by then.
  std::vector<Segment> finish(double end_s) { return advance(end_s); }
  /// Start of the next window not yet returned.
  double next_start() const { return origin_ + static_cast<double>(next_) * stride_; }

 private:
  double window_, stride_, origin_;
  int64_t next_ = 0;
};

struct SurpriseOptions {
  /// Episodes are at least this long: a peak closer to the last cut is ignored.
  double min_episode_s = 1.0;
  /// An episode reaching this length is cut at its most surprising moment
  /// (after min_episode_s), peak or not.
  double max_episode_s = 10.0;
  /// Peaks closer than this are one cut (the larger one wins).
  double merge_s = 0.5;
  /// A peak is a cut when its robust z-score, (e − median) / (1.4826·MAD),
  /// over the surprise of the surrounding baseline_s seconds exceeds this.
  double threshold = 2.0;
  double baseline_s = 30.0;
  /// Samples the baseline needs before any peak counts.
  int min_baseline = 6;
};

/// Cuts at peaks of the surprise signal (e.g. the prediction error of the
/// model's predictor decoder at each probe time). A sample becomes a decision
/// once merge_s seconds of later samples are in, so cuts come with that
/// latency; finish() decides the rest and closes the last episode at the
/// stream's end (the one episode that may be shorter than min_episode_s).
class SurpriseCutter {
 public:
  /// Throws Error for non-positive lengths or min_episode_s > max_episode_s.
  SurpriseCutter(const SurpriseOptions& opt, double start_s);
  std::vector<Segment> push(double t, double surprise);
  std::vector<Segment> finish(double end_s);
  /// Every cut so far (episode boundaries after start_s), in order.
  const std::vector<double>& cuts() const { return cuts_; }
  double last_cut() const { return last_cut_; }

 private:
  struct Sample {
    double t, e;
  };
  void decide(double horizon, std::vector<Segment>& out, bool final_pass);
  bool is_peak(size_t i) const;
  double zscore(size_t i) const;
  void cut_at(double t, std::vector<Segment>& out);

  SurpriseOptions opt_;
  std::deque<Sample> samples_;
  size_t decided_ = 0;  // samples_[0, decided_) are decided
  double last_cut_;
  std::vector<double> cuts_;
};

}  // namespace episodic

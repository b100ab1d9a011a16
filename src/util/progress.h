// episodic/util/progress.h — progress for long work: a bar with rate and ETA.
//
// Usage:
//   episodic::Progress bar("encode", clips.size(), "clips");
//   for (...) { ...; bar.advance(1, "loss 0.012"); }
//   bar.finish();
//
// On a terminal (stderr is a TTY) it redraws one line:
//   encode [#########.........] 450/1000 clips  12.3 clips/s  ETA 0:44  loss 0.012
// Otherwise (logs, CI) it prints a plain line at most every `log_every_s`
// seconds and at the end, so logs stay readable.
// Thread-safety: advance() may be called from several threads.
#pragma once

#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>

namespace episodic {

class Progress {
 public:
  /// total = 0 means unknown (no bar, no ETA; count and rate only). A total
  /// that the count passes (an estimate, e.g. a container's frame count)
  /// grows with the count, so the bar never shows 28/27.
  Progress(std::string label, int64_t total, std::string unit = "items", double log_every_s = 10.0);
  ~Progress();

  /// Adds `n` done items; `status` is shown at the end of the line.
  void advance(int64_t n = 1, const std::string& status = "");
  /// Sets the absolute count (e.g. the step after a resume).
  void set(int64_t done, const std::string& status = "");
  /// Prints the final line (idempotent; also called by the destructor).
  void finish(const std::string& status = "");

  int64_t done() const { return done_; }
  int64_t total() const { return total_; }
  double elapsed_s() const;
  /// Items per second since construction (or since the count was last set
  /// with set(), which also restarts the rate).
  double rate() const;

 private:
  void draw(bool final_line);

  std::string label_, unit_, status_;
  int64_t total_, done_ = 0, rate_base_ = 0;
  double log_every_s_;
  bool tty_, finished_ = false;
  std::chrono::steady_clock::time_point start_, rate_start_, last_draw_;
  std::mutex mu_;
};

/// Formats seconds as H:MM:SS or M:SS.
std::string format_duration(double seconds);

/// True when stderr is a terminal.
bool stderr_is_tty();

}  // namespace episodic

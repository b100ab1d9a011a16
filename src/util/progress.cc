#include "util/progress.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>

namespace episodic {

bool stderr_is_tty() { return ::isatty(2) == 1; }

std::string format_duration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  long t = std::lround(s);
  char buf[32];
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  else std::snprintf(buf, sizeof buf, "%ld:%02ld", t / 60, t % 60);
  return buf;
}

Progress::Progress(std::string label, int64_t total, std::string unit, double log_every_s)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      total_(total),
      log_every_s_(log_every_s),
      tty_(stderr_is_tty()) {
  start_ = rate_start_ = last_draw_ = std::chrono::steady_clock::now();
  if (tty_) draw(false);
}

Progress::~Progress() { finish(); }

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

double Progress::rate() const {
  double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - rate_start_).count();
  return dt > 0 ? static_cast<double>(done_ - rate_base_) / dt : 0.0;
}

void Progress::advance(int64_t n, const std::string& status) {
  std::lock_guard<std::mutex> lock(mu_);
  done_ += n;
  if (total_ > 0 && done_ > total_) total_ = done_;  // a total that was only a hint
  if (!status.empty()) status_ = status;
  draw(false);
}

void Progress::set(int64_t done, const std::string& status) {
  std::lock_guard<std::mutex> lock(mu_);
  done_ = rate_base_ = done;
  if (total_ > 0 && done_ > total_) total_ = done_;
  rate_start_ = std::chrono::steady_clock::now();
  if (!status.empty()) status_ = status;
  draw(false);
}

void Progress::finish(const std::string& status) {
  std::lock_guard<std::mutex> lock(mu_);
  if (finished_) return;
  if (!status.empty()) status_ = status;
  draw(true);
  finished_ = true;
}

void Progress::draw(bool final_line) {
  if (finished_) return;
  auto now = std::chrono::steady_clock::now();
  double since = std::chrono::duration<double>(now - last_draw_).count();
  if (!final_line) {
    if (tty_ && since < 0.1 && done_ != total_) return;
    if (!tty_ && since < log_every_s_) return;
  }
  last_draw_ = now;
  double r = rate();
  std::string line = label_;
  if (total_ > 0) {
    const int width = 24;
    double frac = std::min(1.0, static_cast<double>(done_) / static_cast<double>(total_));
    int fill = static_cast<int>(frac * width);
    line += " [" + std::string(fill, '#') + std::string(width - fill, '.') + "] ";
    line += std::to_string(done_) + "/" + std::to_string(total_) + " " + unit_;
  } else {
    line += " " + std::to_string(done_) + " " + unit_;
  }
  char buf[96];
  std::snprintf(buf, sizeof buf, "  %.2f %s/s", r, unit_.c_str());
  line += buf;
  if (final_line) {
    line += "  took " + format_duration(elapsed_s());
  } else if (total_ > 0 && r > 0) {
    line += "  ETA " + format_duration(static_cast<double>(total_ - done_) / r);
  }
  if (!status_.empty()) line += "  " + status_;
  if (tty_) {
    std::fprintf(stderr, "\r\033[K%s%s", line.c_str(), final_line ? "\n" : "");
  } else {
    std::fprintf(stderr, "%s\n", line.c_str());
  }
  std::fflush(stderr);
}

}  // namespace episodic

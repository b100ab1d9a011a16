// episodic/util/stop_signal.h — Ctrl-C / SIGTERM ask a long job to stop cleanly.
//
// Usage:
//   episodic::StopSignal stop("\nstopping after this step; signal again to quit now\n");
//   while (!stop.requested()) { ...one step... }     // a loop that polls (train)
//   opt.stop = &stop.flag();                          // a loop that reads a flag (watch)
//   std::thread t([&] { stop.wait(); server.stop(); });  // a blocking loop (serve)
//
// The first SIGINT or SIGTERM only sets a flag (and writes `message` to
// stderr); a second one ends the process at once (exit code 130). Files
// already written are safe, because every file is written under a temporary
// name and renamed. The previous handlers are restored by the destructor.
// One StopSignal at a time per process (a second throws Error).
#pragma once

#include <atomic>
#include <string>

namespace episodic {

class StopSignal {
 public:
  /// Installs the SIGINT and SIGTERM handlers. `message` (at most 255
  /// bytes) is what the first signal writes to stderr.
  explicit StopSignal(const std::string& message = "\nstopping; signal again to quit now\n");
  ~StopSignal();
  StopSignal(const StopSignal&) = delete;
  StopSignal& operator=(const StopSignal&) = delete;

  /// True once SIGINT or SIGTERM arrived (or request() was called).
  bool requested() const;
  /// The flag requested() reads, for loops that take a std::atomic<bool>*.
  const std::atomic<bool>& flag() const;
  /// The signal number that arrived, 0 when none (or after request()).
  int signal_number() const;
  /// Asks for a stop from code (tests, a time limit, a failed start).
  void request();
  /// Blocks until a stop is requested; returns at once once it has been.
  void wait() const;
};

}  // namespace episodic

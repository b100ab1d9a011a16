// episodic/train/stop_signal.h — Ctrl-C / SIGTERM ask a long job to stop cleanly.
//
// Usage:
//   episodic::StopSignal stop;             // installs SIGINT + SIGTERM handlers
//   while (!stop.requested()) { ...one step... }
//   // write the final checkpoint, then return normally
//
// The first signal only sets a flag the loop polls; a second SIGINT/SIGTERM
// ends the process at once (exit code 130) — files already written are safe
// because every file is written under a temporary name and renamed.
// The previous handlers are restored by the destructor. One StopSignal at a
// time per process.
#pragma once

namespace episodic {

class StopSignal {
 public:
  StopSignal();
  ~StopSignal();
  StopSignal(const StopSignal&) = delete;
  StopSignal& operator=(const StopSignal&) = delete;

  /// True once SIGINT or SIGTERM arrived (or request() was called).
  bool requested() const;
  /// The signal number that arrived, 0 when none (or after request()).
  int signal_number() const;
  /// Asks for a stop from code (tests, a time limit).
  void request();
};

}  // namespace episodic

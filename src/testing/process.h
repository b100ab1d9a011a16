// episodic/testing/process.h — starting and waiting for other programs in a
// test or benchmark: the episodic binary (episodic_cli.h builds on this),
// ffmpeg as a camera stand-in, a data-parallel worker.
//
// Usage:
//   episodic::testing::SpawnOptions o;  o.log = dir / "ffmpeg.log";
//   pid_t pid = episodic::testing::spawn_process({"ffmpeg", "-i", in, out}, o);
//   ASSERT_GT(pid, 0);
//   EXPECT_EQ(episodic::testing::wait_exit(pid), 0) << episodic::testing::read_log(o.log);
//   int port = episodic::testing::free_port();          // for a server on 127.0.0.1
//
// No shell: arguments are passed as they are. Test-only (library
// episodic_testing). Thread-safe (no shared state).
#pragma once

#include <sys/types.h>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace episodic::testing {

struct SpawnOptions {
  /// stdout (and stderr, unless err_log is set) go to this file, truncated;
  /// empty: both are inherited from the test.
  std::filesystem::path log;
  /// When set, stderr goes to this file instead of `log`.
  std::filesystem::path err_log;
  /// NAME=VALUE entries added to this process's environment (an entry
  /// replaces the variable of the same name).
  std::vector<std::string> env;
};

/// Starts argv[0] (looked up in PATH when it has no '/') with the arguments
/// argv[1..]; returns its pid, or -1 when it cannot be started.
pid_t spawn_process(const std::vector<std::string>& argv, const SpawnOptions& opt = {});

/// Waits for `pid`: its exit status, or 128 + the signal that ended it.
int wait_exit(pid_t pid);

/// Waits at most `seconds` for `pid`: its status as wait_exit gives it, or
/// nothing while it is still running.
std::optional<int> wait_exit_for(pid_t pid, double seconds);

/// A TCP port on 127.0.0.1 that was free a moment ago (the kernel hands out
/// ephemeral ports in turn, so it is not handed out again at once).
int free_port();

/// The content of a log file ("" when it does not exist).
std::string read_log(const std::filesystem::path& path);

}  // namespace episodic::testing

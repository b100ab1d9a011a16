// episodic/testing/episodic_cli.h — running the built `episodic` tool in a
// test, as a user runs it.
//
// Usage (in a gtest; the test is registered with episodic_add_test(... RUNS_EPISODIC)):
//   auto r = episodic::testing::run_episodic("memory info " + db.string());
//   EXPECT_EQ(r.code, 0) << r.out;                      // stdout + stderr
//   episodic::testing::CliOptions o;  o.stdout_file = dir / "out.json";   // stdout only
//   auto j = nlohmann::json::parse(episodic::testing::run_episodic("act ... --json", o).out);
//
// The binary is the one CMake built ($<TARGET_FILE:episodic>); a test
// registered with RUNS_EPISODIC depends on it, so `cmake --build --target
// <test>` builds it first. Test-only (library episodic_testing).
#pragma once

#include <sys/types.h>

#include <filesystem>
#include <string>
#include <vector>

#include "testing/process.h"

namespace episodic::testing {

/// The `episodic` binary of this build.
std::filesystem::path episodic_binary();

struct CliRun {
  int code = -1;    ///< exit status (-1 when it did not exit normally)
  std::string out;  ///< stdout and stderr together, or stdout alone (stdout_file)
};

struct CliOptions {
  /// Put `--threads N` first (0 = leave the default).
  int threads = 0;
  /// When set, stdout goes to this file (stderr is dropped) and `out` is the
  /// file's content: for output that must parse (JSON) without progress bars.
  std::filesystem::path stdout_file;
  /// When set, the command runs in this folder (a path without single quotes).
  std::filesystem::path cwd;
};

/// Runs `episodic <args>` through the shell (args are shell words: quote
/// paths with spaces) and waits for it.
CliRun run_episodic(const std::string& args, const CliOptions& opt = {});

/// Starts `episodic <args>` without a shell, stdout and stderr to `log`, and
/// returns its pid (-1 when it cannot start); wait with wait_exit (process.h).
pid_t spawn_episodic(const std::vector<std::string>& args, const std::filesystem::path& log, int threads = 0);
/// The same with the logs and environment of `opt` (process.h).
pid_t spawn_episodic(const std::vector<std::string>& args, const SpawnOptions& opt, int threads = 0);

}  // namespace episodic::testing

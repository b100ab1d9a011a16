// episodic/service/testing/server_process.h — a real `episodic serve` for tests.
//
// Usage (in a gtest):
//   episodic::testing::Server s("memory.db", "serve.log", {"--api-key", "k"});
//   httplib::Client c = s.client();          // 127.0.0.1:<the free port it bound>
//   auto r = c.Get("/health");
//   s.kill9();                               // or SIGTERM at the end of scope
//
// The server is started with --port 0 and its stdout/stderr in `log`; the
// constructor waits (bounded) for its "listening on" line and for /ready.
#pragma once

#include <fcntl.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "testing/episodic_cli.h"
#include "util/file_util.h"

namespace episodic::testing {

namespace fs = std::filesystem;

/// Starts `episodic --threads 1 ARGS...` with stdout and stderr to `log`.
inline pid_t spawn(const std::vector<std::string>& args, const fs::path& log) {
  return spawn_episodic(args, log, /*threads=*/1);
}

/// A running `episodic serve` (--threads 8 unless `extra` names it), stopped
/// (SIGTERM) at the end.
struct Server {
  pid_t pid = -1;
  int port = 0;
  fs::path log;

  Server(const fs::path& db, const fs::path& log_file, const std::vector<std::string>& extra = {}) {
    log = log_file;
    std::vector<std::string> args = {"serve", "--memory", db.string(), "--port", "0", "--poll-ms", "100"};
    if (std::find(extra.begin(), extra.end(), "--threads") == extra.end())
      args.insert(args.end(), {"--threads", "8"});
    args.insert(args.end(), extra.begin(), extra.end());
    pid = spawn(args, log);
    EXPECT_GT(pid, 0);
    const std::regex re("listening on http://127\\.0\\.0\\.1:(\\d+)/");
    for (int i = 0; i < 600 && port == 0; ++i) {
      std::smatch m;
      std::string text;
      std::error_code ec;
      if (fs::exists(log, ec)) text = read_file(log);
      if (std::regex_search(text, m, re)) port = std::stoi(m[1]);
      else std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    EXPECT_GT(port, 0) << read_file(log);
    for (int i = 0; i < 600; ++i) {  // until the model and memory are loaded
      auto r = client().Get("/ready");
      if (r && r->status == 200) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    ADD_FAILURE() << "server never became ready: " << read_file(log);
  }
  httplib::Client client() const {
    httplib::Client c("127.0.0.1", port);
    c.set_connection_timeout(5);
    c.set_read_timeout(60);
    c.set_write_timeout(60);
    return c;
  }
  void kill9() {
    if (pid > 0) ::kill(pid, SIGKILL), waitpid(pid, nullptr, 0);
    pid = -1;
  }
  ~Server() {
    if (pid > 0) {
      ::kill(pid, SIGTERM);
      int st = 0;
      waitpid(pid, &st, 0);
    }
  }
};

}  // namespace episodic::testing

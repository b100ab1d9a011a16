#include "testing/episodic_cli.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <iterator>

#ifndef EPISODIC_BIN
#error "EPISODIC_BIN must name the episodic binary"
#endif

extern char** environ;

namespace episodic::testing {

std::filesystem::path episodic_binary() { return EPISODIC_BIN; }

CliRun run_episodic(const std::string& args, const CliOptions& opt) {
  std::string cmd = episodic_binary().string();
  if (opt.threads > 0) cmd += " --threads " + std::to_string(opt.threads);
  cmd += " " + args + (opt.stdout_file.empty() ? " 2>&1" : " 2>/dev/null >'" + opt.stdout_file.string() + "'");
  CliRun r;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf{};
  for (size_t n; (n = std::fread(buf.data(), 1, buf.size(), p)) > 0;) r.out.append(buf.data(), n);
  const int st = ::pclose(p);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  if (!opt.stdout_file.empty()) {
    std::ifstream in(opt.stdout_file);
    r.out.assign(std::istreambuf_iterator<char>(in), {});
  }
  return r;
}

pid_t spawn_episodic(const std::vector<std::string>& args, const std::filesystem::path& log, int threads) {
  std::vector<std::string> all = {episodic_binary().string()};
  if (threads > 0) all.insert(all.end(), {"--threads", std::to_string(threads)});
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  return rc == 0 ? pid : -1;
}

}  // namespace episodic::testing

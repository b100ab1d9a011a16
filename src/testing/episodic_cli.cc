#include "testing/episodic_cli.h"

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <iterator>

#ifndef EPISODIC_BIN
#error "EPISODIC_BIN must name the episodic binary"
#endif

namespace episodic::testing {

std::filesystem::path episodic_binary() { return EPISODIC_BIN; }

CliRun run_episodic(const std::string& args, const CliOptions& opt) {
  std::string cmd = (opt.cwd.empty() ? "" : "cd '" + opt.cwd.string() + "' && ") + episodic_binary().string();
  if (opt.threads > 0) cmd += " --threads " + std::to_string(opt.threads);
  cmd += " " + args +
         (opt.stdout_file.empty() ? " 2>&1" : " 2>/dev/null >'" + opt.stdout_file.string() + "'");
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

pid_t spawn_episodic(const std::vector<std::string>& args, const SpawnOptions& opt, int threads) {
  std::vector<std::string> all = {episodic_binary().string()};
  if (threads > 0) all.insert(all.end(), {"--threads", std::to_string(threads)});
  all.insert(all.end(), args.begin(), args.end());
  return spawn_process(all, opt);
}

pid_t spawn_episodic(const std::vector<std::string>& args, const std::filesystem::path& log, int threads) {
  SpawnOptions o;
  o.log = log;
  return spawn_episodic(args, o, threads);
}

}  // namespace episodic::testing

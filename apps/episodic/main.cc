// The `episodic` command-line tool: one binary, one subcommand per task.
#include <ATen/Parallel.h>

#include <csignal>
#include <cstdio>
#include <exception>
#include <string>
#include <thread>

#include "apps/episodic/commands.h"
#include "util/memory_tuning.h"

namespace episodic::cli {
namespace {
GlobalOptions g_options;
}
const GlobalOptions& global_options() { return g_options; }
}  // namespace episodic::cli

int main(int argc, char** argv) {
  // Freed frame buffers and tensors are reused, not taken from the kernel
  // again page by page (util/memory_tuning.h).
  episodic::keep_freed_memory_for_reuse();
  using namespace episodic::cli;
  // A peer that goes away (a data-parallel rank, an HTTP client, a closed
  // pipe) must surface as an error on the write, not end the process.
  std::signal(SIGPIPE, SIG_IGN);
  CLI::App app{
      "episodic — an episodic memory for video: encode, memorise, recall, "
      "reconstruct and predict episodes (Deep Episodic Memory, RA-L 2018)."};
  app.set_help_all_flag("--help-all", "Show help for every subcommand");
  app.require_subcommand(1);
  app.option_defaults()->always_capture_default();
  app.add_option("--threads", g_options.threads, "CPU threads for tensor work (0 = number of cores)")
      ->check(CLI::NonNegativeNumber);
  app.parse_complete_callback([] {
    int n = g_options.threads > 0 ? g_options.threads : static_cast<int>(std::thread::hardware_concurrency());
    if (n < 1) n = 1;
    at::set_num_threads(n);
  });

  add_dataset_commands(app);
  add_model_commands(app);
  add_eval_commands(app);
  add_memory_commands(app);
  add_robot_commands(app);
  add_train_commands(app);
  add_serve_commands(app);
  add_watch_commands(app);

  std::string cmd = "episodic";
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    for (const CLI::App* sub = &app; sub != nullptr;) {
      auto subs = sub->get_subcommands();
      if (subs.empty()) break;
      sub = subs.front();
      cmd += " " + sub->get_name();
    }
    std::fprintf(stderr, "%s: error: %s\n", cmd.c_str(), e.what());
    return 1;
  }
  return 0;
}

// episodic/apps/episodic/commands.h — the subcommands of the `episodic` tool.
//
// Each command group lives in its own cmd_<group>.cc and registers itself on
// the app. Callbacks throw episodic::Error for bad input; main() turns that
// into one line `episodic <cmd>: error: <message>` and exit code 1.
#pragma once

#include <CLI/CLI.hpp>

namespace episodic::cli {

/// Options shared by every command (set before any callback runs).
struct GlobalOptions {
  int threads = 0;  ///< libtorch intra-op threads; 0 = number of cores
};
const GlobalOptions& global_options();

void add_dataset_commands(CLI::App& app);  // dataset synth|inspect|preview|cache
void add_model_commands(CLI::App& app);    // model info
void add_eval_commands(CLI::App& app);     // eval retrieval|psnr, report
void add_memory_commands(CLI::App& app);   // memorize, recall, memory, reconstruct, predict
void add_robot_commands(CLI::App& app);    // act, eval act (after add_eval_commands)
void add_train_commands(CLI::App& app);    // train, train report
void add_serve_commands(CLI::App& app);    // serve
void add_watch_commands(CLI::App& app);    // watch, eval watch, eval early (after add_eval_commands)
}  // namespace episodic::cli

// `episodic dataset ...` — placeholder until the data component lands.
#include "apps/episodic/commands.h"

namespace episodic::cli {
void add_dataset_commands(CLI::App& app) {
  auto* ds = app.add_subcommand("dataset", "Make, inspect, preview and cache datasets");
  ds->require_subcommand(1);
}
}  // namespace episodic::cli

// `episodic model info` — layers, output shapes, parameter counts and FLOPs.
#include <cstdio>
#include <string>

#include "apps/episodic/commands.h"
#include "model/checkpoint.h"
#include "model/model_info.h"
#include "model/model_options.h"
#include "util/error.h"

namespace episodic::cli {
namespace {

struct InfoArgs {
  std::string preset = "cpu-64";
  std::string checkpoint;
  bool json = false;
};

}  // namespace

void add_model_commands(CLI::App& app) {
  auto* model = app.add_subcommand("model", "Inspect the network and its presets");
  model->require_subcommand(1);
  auto args = std::make_shared<InfoArgs>();
  auto* info = model->add_subcommand(
      "info",
      "Print the layers, output shapes, parameter counts and FLOPs per clip of a preset "
      "or a checkpoint");
  std::string names;
  for (const auto& n : preset_names()) names += (names.empty() ? "" : ", ") + n;
  info->add_option("--preset", args->preset, "Model preset (" + names + ")");
  info->add_option("--checkpoint", args->checkpoint,
                   "Describe the network stored in this checkpoint instead of a preset");
  info->add_flag("--json", args->json, "Print JSON instead of a table");
  info->callback([args] {
    ModelOptions o;
    std::string fingerprint;
    if (!args->checkpoint.empty()) {
      Checkpoint c = load_checkpoint(args->checkpoint);
      o = c.options;
      fingerprint = model_fingerprint(c.model);
    } else {
      o = preset(args->preset);
    }
    ModelInfo mi = describe_model(o);
    if (args->json) {
      std::printf("%s\n", model_info_json(mi).c_str());
    } else {
      std::printf("%s", format_model_info(mi).c_str());
      if (!fingerprint.empty()) std::printf("fingerprint: %s\n", fingerprint.c_str());
    }
  });
}

}  // namespace episodic::cli

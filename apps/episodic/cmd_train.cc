// `episodic train` and its chart, `episodic train report RUN_DIR`
// (`episodic report` is the evaluation report).
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

#include "apps/episodic/commands.h"
#include "train/metrics_log.h"
#include "train/recipe.h"
#include "train/run_dir.h"
#include "train/train_options.h"
#include "train/trainer.h"
#include "train/training_chart.h"
#include "util/error.h"

namespace episodic::cli {
namespace {
namespace fs = std::filesystem;

std::string recipe_help() {
  std::string h = "Training recipe (";
  for (const auto& n : recipe_names()) h += (h.back() == '(' ? "" : ", ") + n;
  return h + "; docs/training.md)";
}

// The flags that set one training option each: flag, config key
// (train/train_options.h), help, check. A flag is applied over the config
// only when it was given; the keys are the config file's, so flags and files
// can never name a field differently.
enum class Check { kNone, kPositive, kNonNegative };
struct OptionFlag {
  const char* flag;
  const char* key;
  const char* help;
  Check check = Check::kNone;
};
const std::vector<OptionFlag>& option_flags() {
  static const std::vector<OptionFlag> f = {
      {"--data", "data.dataset", "Dataset folder (the clip cache is built first)"},
      {"--cache", "data.cache", "Clip cache folder (episodic dataset cache)"},
      {"--preset", "preset", "Model preset (paper-128, cpu-64, tiny, ...)"},
      {"--out", "out", "Run folder: checkpoints, metrics.jsonl, chart"},
      {"--steps", "schedule.steps", "Stop at this step", Check::kPositive},
      {"--epochs", "schedule.epochs", "Stop after this many epochs", Check::kPositive},
      {"--minutes", "schedule.minutes", "Stop after this many minutes", Check::kPositive},
      {"--batch", "batch", "Clips per step and process", Check::kPositive},
      {"--resume", "resume", "Continue the newest checkpoint in --out"},
      {"--seed", "seed", "Seed of data order, initial weights, dropout, noise"},
      {"--device", "device", "cpu or cuda[:N]"},
      {"--recipe", "recipe", ""},  // help: recipe_help()
      {"--no-dropout", "no_dropout", "Train without dropout and latent noise"},
      {"--init-from", "init_from",
       "Start a new run from this model's weights (a model.pt or checkpoint of the same network)"},
      {"--freeze-encoder", "freeze_encoder",
       "Train the decoders only; the encoder keeps the weights of --init-from"},
      {"--lr", "optim.lr", "Initial learning rate lr0", Check::kPositive},
      {"--lr-decay", "optim.lr_decay", "lr = lr0*exp(-decay*step)", Check::kNonNegative},
      {"--clip-grad-norm", "optim.clip_grad_norm",
       "Scale the gradients down to this global L2 norm before each step (0 = off)", Check::kNonNegative},
      {"--val-every", "schedule.val_every", "Validate every N steps", Check::kPositive},
      {"--val-fraction", "data.val_fraction",
       "Fraction held out for validation when the dataset has no validation split"},
      {"--checkpoint-every", "schedule.checkpoint_every", "Checkpoint every N steps", Check::kPositive},
      {"--keep", "schedule.keep_checkpoints", "Keep the newest K checkpoints", Check::kPositive},
      {"--log-every", "schedule.log_every", "Metrics line every N steps", Check::kPositive},
      {"--loader-threads", "data.loader_threads", "Background batch reader threads", Check::kPositive},
      {"--world-size", "distributed.world_size", "Processes training together (env WORLD_SIZE)"},
      {"--rank", "distributed.rank", "This process's rank (env RANK)"},
      {"--master-addr", "distributed.master_addr", "Rendezvous address of rank 0 (env MASTER_ADDR)"},
      {"--master-port", "distributed.master_port", "Rendezvous port (env MASTER_PORT)"},
      {"--backend", "distributed.backend", "auto, gloo or nccl"},
      {"--dist-timeout", "distributed.timeout_s",
       "Seconds the ranks may start apart (rendezvous), and the longest wait of one collective; "
       "a rank that dies stops the others within seconds anyway",
       Check::kPositive},
  };
  return f;
}

// Registers one flag bound to its field of `values` (whose defaults --help shows).
CLI::Option* add_option_flag(CLI::App* cmd, const OptionFlag& f, const std::string& help,
                             TrainOptions& values) {
  CLI::Option* o = std::visit(
      [&](auto* field) -> CLI::Option* {
        if constexpr (std::is_same_v<decltype(field), bool*>) return cmd->add_flag(f.flag, *field, help);
        else return cmd->add_option(f.flag, *field, help);
      },
      option_ref(values, f.key));
  if (f.check == Check::kPositive) o->check(CLI::PositiveNumber);
  if (f.check == Check::kNonNegative) o->check(CLI::NonNegativeNumber);
  return o;
}

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? NAN : s / v.size();
}

void print_summary(const TrainSummary& s) {
  std::printf("trained preset %s (%lld parameters): step %lld -> %lld in %.1f min%s\n", s.preset.c_str(),
              static_cast<long long>(s.parameters), static_cast<long long>(s.start_step),
              static_cast<long long>(s.final_step), s.minutes, s.interrupted ? " (stopped by signal)" : "");
  if (s.time_capped)
    std::printf("TRAINING CUT SHORT: the minutes cap stopped it at step %lld of %lld\n",
                static_cast<long long>(s.final_step), static_cast<long long>(s.target_steps));
  std::printf("train loss (last window) %.5f\n", s.last_train_loss);
  if (s.last_val) {
    const ValMetrics& v = *s.last_val;
    std::printf("validation at step %lld on %lld clips: loss %.5f (recon %.5f, pred %.5f)\n",
                static_cast<long long>(v.step), static_cast<long long>(v.clips), v.loss, v.loss_recon,
                v.loss_pred);
    std::printf("PSNR dB reconstruction [%s] mean %.2f\n", join_values(v.psnr_recon, 2).c_str(),
                mean(v.psnr_recon));
    std::printf("PSNR dB prediction     [%s] mean %.2f\n", join_values(v.psnr_pred, 2).c_str(),
                mean(v.psnr_pred));
    std::printf("PSNR dB mean-colour baseline [%s] mean %.2f\n", join_values(v.psnr_baseline, 2).c_str(),
                mean(v.psnr_baseline));
  }
  std::printf("checkpoint %s\nmodel %s\n", s.checkpoint.string().c_str(), s.model.string().c_str());
  if (!s.chart.empty()) std::printf("chart %s\n", s.chart.string().c_str());
}

void run_report(const std::string& run_dir, const std::string& png) {
  RunDir run(run_dir);
  if (!fs::exists(run.metrics_path()))
    throw Error("'" + run_dir + "' has no metrics.jsonl (is it a training run folder?)");
  auto records = read_metrics(run.metrics_path());
  const fs::path out = png.empty() ? run.chart_path() : fs::path(png);
  save_training_chart(records, out);
  const nlohmann::json* last_train = nullptr;
  const nlohmann::json* last_val = nullptr;
  const nlohmann::json* cut_short = nullptr;
  for (const auto& r : records) {
    if (r["kind"] == "stop") cut_short = &r;
    else (r["kind"] == "val" ? last_val : last_train) = &r;
  }
  if (cut_short)
    std::printf("TRAINING CUT SHORT: the minutes cap stopped it at step %lld of %lld\n",
                static_cast<long long>((*cut_short)["step"].get<int64_t>()),
                static_cast<long long>((*cut_short)["target_steps"].get<int64_t>()));
  if (last_train)
    std::printf("last training record: step %lld, loss %.5f\n",
                static_cast<long long>((*last_train)["step"].get<int64_t>()),
                (*last_train)["loss"].get<double>());
  if (last_val) {
    std::printf(
        "last validation: step %lld, loss %.5f, PSNR recon mean %.2f, pred mean %.2f, "
        "mean-colour baseline %.2f dB\n",
        static_cast<long long>((*last_val)["step"].get<int64_t>()), (*last_val)["loss"].get<double>(),
        mean((*last_val)["psnr_recon"].get<std::vector<double>>()),
        mean((*last_val)["psnr_pred"].get<std::vector<double>>()),
        mean((*last_val)["psnr_baseline"].get<std::vector<double>>()));
  }
  std::printf("chart %s\n", out.string().c_str());
}

void add_report(CLI::App& parent, const std::string& name) {
  // A subcommand of `train`: `episodic train report RUN_DIR`.
  auto rep = std::make_shared<std::pair<std::string, std::string>>();
  auto* cmd = parent.add_subcommand(
      name, "Draw the training chart (losses, validation PSNR) of a training run folder");
  cmd->add_option("RUN_DIR", rep->first, "Run folder written by `episodic train`")->required();
  cmd->add_option("--png", rep->second, "Where to write the chart (default RUN_DIR/training.png)");
  cmd->callback([rep] { run_report(rep->first, rep->second); });
}

}  // namespace

void add_train_commands(CLI::App& app) {
  auto config = std::make_shared<std::string>();
  auto values = std::make_shared<TrainOptions>();  // the flags' values
  auto* cmd = app.add_subcommand("train",
                                 "Train the composite ConvLSTM model on a dataset or clip cache (resumable, "
                                 "data-parallel across processes)");
  cmd->fallthrough();
  auto* o_config = cmd->add_option("--config", *config,
                                   "JSON file with training options (docs/training.md); flags override it");
  auto given = std::make_shared<std::map<std::string, CLI::Option*>>();  // by config key
  for (const OptionFlag& f : option_flags())
    (*given)[f.key] = add_option_flag(cmd, f, f.key == std::string("recipe") ? recipe_help() : f.help,
                                      *values);

  add_report(*cmd, "report");

  cmd->callback([=] {
    if (!cmd->get_subcommands().empty()) return;  // `train report` ran instead
    const TrainOptions& f = *values;
    auto has = [&](const char* key) { return given->at(key)->count() > 0; };
    TrainOptions o;
    // Precedence: defaults < the run's own run.json (with --resume) < --config < flags.
    if (f.resume && has("out")) {
      RunDir run(f.out);
      if (fs::exists(run.options_path())) {
        apply_config_file(run.options_path(), o);
        o.distributed = DistributedOptions{};  // the launch decides the topology
      }
    }
    if (o_config->count()) apply_config_file(*config, o);
    // A data source given by flag replaces the other one; one stop condition
    // given by flag replaces all of the config's.
    if (has("data.dataset") && !has("data.cache")) o.data.cache.clear();
    if (has("data.cache") && !has("data.dataset")) o.data.dataset.clear();
    if (has("schedule.steps") || has("schedule.epochs") || has("schedule.minutes"))
      o.schedule.steps = 0, o.schedule.epochs = 0, o.schedule.minutes = 0;
    for (const OptionFlag& flag : option_flags())
      if (has(flag.key)) copy_option(flag.key, f, o);
    o.resume = f.resume;
    distributed_from_env(o.distributed, has("distributed.world_size"), has("distributed.rank"),
                         has("distributed.master_addr"), has("distributed.master_port"));
    o.device = device_for_local_rank(o.device);
    TrainSummary s = train(o);
    if (o.distributed.rank == 0) print_summary(s);
  });
}

}  // namespace episodic::cli

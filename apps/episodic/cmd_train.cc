// `episodic train` and its chart, `episodic train report RUN_DIR`
// (`episodic report` is the evaluation report).
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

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

// Flag values; each is applied over the config only when it was given.
struct TrainFlags {
  std::string config, data, cache, preset, out, device, recipe, master_addr, backend;
  int64_t steps = 0, batch = 0, val_every = 0, checkpoint_every = 0, log_every = 0;
  double epochs = 0, minutes = 0, lr = 0, lr_decay = 0, clip = 0, val_fraction = 0, dist_timeout = 0;
  uint64_t seed = 0;
  int keep = 0, world_size = 1, rank = 0, master_port = 0, loader_threads = 0;
  bool resume = false, no_dropout = false;
};

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? NAN : s / v.size();
}

void print_summary(const TrainSummary& s) {
  std::printf("trained preset %s (%lld parameters): step %lld -> %lld in %.1f min%s\n",
              s.preset.c_str(), static_cast<long long>(s.parameters),
              static_cast<long long>(s.start_step), static_cast<long long>(s.final_step),
              s.minutes, s.interrupted ? " (stopped by signal)" : "");
  std::printf("train loss (last window) %.5f\n", s.last_train_loss);
  if (s.last_val) {
    const ValMetrics& v = *s.last_val;
    std::printf("validation at step %lld on %lld clips: loss %.5f (recon %.5f, pred %.5f)\n",
                static_cast<long long>(v.step), static_cast<long long>(v.clips), v.loss,
                v.loss_recon, v.loss_pred);
    std::printf("PSNR dB reconstruction [%s] mean %.2f\n", join_values(v.psnr_recon, 2).c_str(),
                mean(v.psnr_recon));
    std::printf("PSNR dB prediction     [%s] mean %.2f\n", join_values(v.psnr_pred, 2).c_str(),
                mean(v.psnr_pred));
    std::printf("PSNR dB mean-colour baseline [%s] mean %.2f\n",
                join_values(v.psnr_baseline, 2).c_str(), mean(v.psnr_baseline));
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
  for (const auto& r : records) (r["kind"] == "val" ? last_val : last_train) = &r;
  if (last_train)
    std::printf("last training record: step %lld, loss %.5f\n",
                static_cast<long long>((*last_train)["step"].get<int64_t>()),
                (*last_train)["loss"].get<double>());
  if (last_val) {
    std::printf("last validation: step %lld, loss %.5f, PSNR recon mean %.2f, pred mean %.2f, "
                "mean-colour baseline %.2f dB\n",
                static_cast<long long>((*last_val)["step"].get<int64_t>()),
                (*last_val)["loss"].get<double>(),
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
  auto f = std::make_shared<TrainFlags>();
  {  // so that --help shows the real defaults
    const TrainOptions d;
    f->preset = d.preset;
    f->device = d.device;
    f->recipe = d.recipe;
    f->batch = d.batch;
    f->seed = d.seed;
    f->lr = d.optim.lr;
    f->lr_decay = d.optim.lr_decay;
    f->clip = d.optim.clip_grad_norm;
    f->val_every = d.schedule.val_every;
    f->val_fraction = d.data.val_fraction;
    f->checkpoint_every = d.schedule.checkpoint_every;
    f->keep = d.schedule.keep_checkpoints;
    f->log_every = d.schedule.log_every;
    f->loader_threads = d.data.loader_threads;
    f->master_addr = d.distributed.master_addr;
    f->master_port = d.distributed.master_port;
    f->backend = d.distributed.backend;
    f->dist_timeout = d.distributed.timeout_s;
  }
  auto* cmd = app.add_subcommand(
      "train", "Train the composite ConvLSTM model on a dataset or clip cache (resumable, "
               "data-parallel across processes)");
  cmd->fallthrough();
  auto* o_config = cmd->add_option("--config", f->config,
      "JSON file with training options (docs/training.md); flags override it");
  auto* o_data = cmd->add_option("--data", f->data, "Dataset folder (the clip cache is built first)");
  auto* o_cache = cmd->add_option("--cache", f->cache, "Clip cache folder (episodic dataset cache)");
  auto* o_preset = cmd->add_option("--preset", f->preset, "Model preset (paper-128, cpu-64, tiny, ...)");
  auto* o_out = cmd->add_option("--out", f->out, "Run folder: checkpoints, metrics.jsonl, chart");
  auto* o_steps = cmd->add_option("--steps", f->steps, "Stop at this step")->check(CLI::PositiveNumber);
  auto* o_epochs = cmd->add_option("--epochs", f->epochs, "Stop after this many epochs")->check(CLI::PositiveNumber);
  auto* o_minutes = cmd->add_option("--minutes", f->minutes, "Stop after this many minutes")->check(CLI::PositiveNumber);
  auto* o_batch = cmd->add_option("--batch", f->batch, "Clips per step and process")->check(CLI::PositiveNumber);
  auto* o_resume = cmd->add_flag("--resume", f->resume, "Continue the newest checkpoint in --out");
  auto* o_seed = cmd->add_option("--seed", f->seed, "Seed of data order, initial weights, dropout, noise");
  auto* o_device = cmd->add_option("--device", f->device, "cpu or cuda[:N]");
  auto* o_recipe = cmd->add_option("--recipe", f->recipe, recipe_help());
  auto* o_nodrop = cmd->add_flag("--no-dropout", f->no_dropout, "Train without dropout and latent noise");
  auto* o_lr = cmd->add_option("--lr", f->lr, "Initial learning rate lr0")->check(CLI::PositiveNumber);
  auto* o_decay = cmd->add_option("--lr-decay", f->lr_decay, "lr = lr0*exp(-decay*step)")->check(CLI::NonNegativeNumber);
  auto* o_clip = cmd->add_option("--clip-grad-norm", f->clip,
      "Scale the gradients down to this global L2 norm before each step (0 = off)")->check(CLI::NonNegativeNumber);
  auto* o_val_every = cmd->add_option("--val-every", f->val_every, "Validate every N steps")->check(CLI::PositiveNumber);
  auto* o_val_frac = cmd->add_option("--val-fraction", f->val_fraction,
      "Fraction held out for validation when the dataset has no validation split");
  auto* o_ckpt_every = cmd->add_option("--checkpoint-every", f->checkpoint_every, "Checkpoint every N steps")->check(CLI::PositiveNumber);
  auto* o_keep = cmd->add_option("--keep", f->keep, "Keep the newest K checkpoints")->check(CLI::PositiveNumber);
  auto* o_log_every = cmd->add_option("--log-every", f->log_every, "Metrics line every N steps")->check(CLI::PositiveNumber);
  auto* o_loader = cmd->add_option("--loader-threads", f->loader_threads, "Background batch reader threads")->check(CLI::PositiveNumber);
  auto* o_ws = cmd->add_option("--world-size", f->world_size, "Processes training together (env WORLD_SIZE)");
  auto* o_rank = cmd->add_option("--rank", f->rank, "This process's rank (env RANK)");
  auto* o_addr = cmd->add_option("--master-addr", f->master_addr, "Rendezvous address of rank 0 (env MASTER_ADDR)");
  auto* o_port = cmd->add_option("--master-port", f->master_port, "Rendezvous port (env MASTER_PORT)");
  auto* o_backend = cmd->add_option("--backend", f->backend, "auto, gloo or nccl");
  auto* o_dist_timeout = cmd->add_option("--dist-timeout", f->dist_timeout,
      "Seconds the ranks may start apart (rendezvous), and the longest wait of one collective; "
      "a rank that dies stops the others within seconds anyway")->check(CLI::PositiveNumber);

  add_report(*cmd, "report");

  cmd->callback([=] {
    if (!cmd->get_subcommands().empty()) return;  // `train report` ran instead
    TrainOptions o;
    // Precedence: defaults < the run's own run.json (with --resume) < --config < flags.
    if (f->resume && o_out->count()) {
      RunDir run(f->out);
      if (fs::exists(run.options_path())) {
        apply_config_file(run.options_path(), o);
        o.distributed = DistributedOptions{};  // the launch decides the topology
      }
    }
    if (o_config->count()) apply_config_file(f->config, o);
    if (o_data->count()) {
      o.data.dataset = f->data;
      if (!o_cache->count()) o.data.cache.clear();
    }
    if (o_cache->count()) {
      o.data.cache = f->cache;
      if (!o_data->count()) o.data.dataset.clear();
    }
    if (o_preset->count()) o.preset = f->preset;
    if (o_out->count()) o.out = f->out;
    if (o_steps->count() || o_epochs->count() || o_minutes->count())
      o.schedule.steps = 0, o.schedule.epochs = 0, o.schedule.minutes = 0;
    if (o_steps->count()) o.schedule.steps = f->steps;
    if (o_epochs->count()) o.schedule.epochs = f->epochs;
    if (o_minutes->count()) o.schedule.minutes = f->minutes;
    if (o_batch->count()) o.batch = f->batch;
    o.resume = f->resume;
    if (o_seed->count()) o.seed = f->seed;
    if (o_device->count()) o.device = f->device;
    if (o_recipe->count()) o.recipe = f->recipe;
    if (o_nodrop->count()) o.no_dropout = true;
    if (o_lr->count()) o.optim.lr = f->lr;
    if (o_decay->count()) o.optim.lr_decay = f->lr_decay;
    if (o_clip->count()) o.optim.clip_grad_norm = f->clip;
    if (o_val_every->count()) o.schedule.val_every = f->val_every;
    if (o_val_frac->count()) o.data.val_fraction = f->val_fraction;
    if (o_ckpt_every->count()) o.schedule.checkpoint_every = f->checkpoint_every;
    if (o_keep->count()) o.schedule.keep_checkpoints = f->keep;
    if (o_log_every->count()) o.schedule.log_every = f->log_every;
    if (o_loader->count()) o.data.loader_threads = f->loader_threads;
    if (o_ws->count()) o.distributed.world_size = f->world_size;
    if (o_rank->count()) o.distributed.rank = f->rank;
    if (o_addr->count()) o.distributed.master_addr = f->master_addr;
    if (o_port->count()) o.distributed.master_port = f->master_port;
    if (o_backend->count()) o.distributed.backend = f->backend;
    if (o_dist_timeout->count()) o.distributed.timeout_s = f->dist_timeout;
    distributed_from_env(o.distributed, o_ws->count() > 0, o_rank->count() > 0,
                         o_addr->count() > 0, o_port->count() > 0);
    o.device = device_for_local_rank(o.device);
    TrainSummary s = train(o);
    if (o.distributed.rank == 0) print_summary(s);
  });
}

}  // namespace episodic::cli

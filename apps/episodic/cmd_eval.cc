// `episodic eval retrieval|psnr` and `episodic report`: the paper's evaluation.
//
//   episodic eval retrieval --model run/ckpt.pt --data cache/synth-64 --baselines all --report runs/x/report
//   episodic eval psnr --model run/ckpt.pt --data cache/synth-64 --report runs/x/report
//   episodic report runs/x/report
//
// The flags; the pipelines are eval/evaluation.h. Design and file formats:
// docs/evaluation.md.
#include <cstdio>
#include <iostream>

#include "apps/episodic/commands.h"
#include "eval/evaluation.h"
#include "eval/report.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic::cli {
namespace {

namespace fs = std::filesystem;

// Where the results go and how they are printed.
struct OutputArgs {
  std::string out, report;
  bool json = false;
};

struct RetrievalArgs {
  eval::RetrievalEvalOptions eval;
  OutputArgs output;
};

struct PsnrArgs {
  eval::PsnrEvalOptions eval;
  OutputArgs output;
};

void add_common(CLI::App* c, eval::EvalInput& a, OutputArgs& o, bool model_required) {
  auto* m = c->add_option("--model", a.model, "Checkpoint of the trained network (episodic train)");
  if (model_required) m->required();
  c->add_option("--data", a.data, "Clip cache folder (dataset cache) or dataset root");
  c->add_option("--split", a.split, "Labelled split to evaluate (\"\" = every clip)");
  c->add_option("--format", a.format, "Dataset layout when --data is a dataset root");
  c->add_option("--size", a.size, "Frame size when decoding videos without a model")
      ->check(CLI::PositiveNumber);
  c->add_option("--max-clips", a.max_clips, "Evaluate a seeded random subset of this many clips (0 = all)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--seed", a.seed, "Seed of folds, subsets and baseline training");
  c->add_option("--batch", a.batch, "Clips per forward pass")->check(CLI::PositiveNumber);
  c->add_option("--device", a.device, "cpu or cuda[:N]");
  c->add_option("--out", o.out, "Folder for the result files (default runs/eval)");
  c->add_option("--report", o.report, "Write the results into this folder and (re)build its index.html");
  c->add_flag("--json", o.json, "Print the results as JSON instead of a Markdown table");
}

fs::path output_dir(const OutputArgs& a) {
  if (!a.report.empty() && !a.out.empty() && fs::weakly_canonical(a.report) != fs::weakly_canonical(a.out))
    throw Error("--out '" + a.out + "' and --report '" + a.report +
                "' differ; a report lives beside its results, give one folder");
  if (!a.report.empty()) return a.report;
  return a.out.empty() ? fs::path("runs/eval") : fs::path(a.out);
}

void print_table(const viz::Table& t, const eval::ChanceLevel& c, int top) {
  std::cout << t.to_markdown();
  std::printf("\nchance level (class prior): P@1 %.2f %%, mAP@%d %.2f %%\n", 100 * c.precision_first.mean,
              top, 100 * c.map.mean);
}

void run_retrieval_command(RetrievalArgs& a) {
  a.eval.out_dir = output_dir(a.output);
  a.eval.threads = global_options().threads;
  const eval::RetrievalEvaluation e = eval::run_retrieval_evaluation(a.eval);
  const auto& res = e.result;
  if (a.output.json) {
    std::cout << eval::retrieval_json(res, e.options);
  } else {
    print_table(res.table, res.chance, a.eval.top);
    if (!res.structure.empty())
      std::cout << "\nlatent structure (mean cosine similarity)\n" << res.structure_table.to_markdown();
  }
  for (const auto& f : res.failures)
    std::fprintf(stderr, "episodic eval retrieval: warning: %s\n", f.c_str());
  std::fprintf(stderr, "results in %s (retrieval.md, retrieval.csv, retrieval.json)\n",
               a.eval.out_dir.c_str());
  if (!a.output.report.empty())
    std::fprintf(stderr, "report: %s\n", eval::build_report(a.output.report, "episodic evaluation").c_str());
}

void run_psnr_command(PsnrArgs& a) {
  a.eval.out_dir = output_dir(a.output);
  a.eval.threads = global_options().threads;
  const eval::PsnrEvaluation e = eval::run_psnr_evaluation(a.eval);
  if (a.output.json) std::cout << read_file(a.eval.out_dir / "psnr.json");
  else std::cout << e.table.to_markdown();
  std::fprintf(stderr, "results in %s (psnr.md, psnr.csv, psnr.json, psnr.png, psnr_examples.png)\n",
               a.eval.out_dir.c_str());
  if (!a.output.report.empty())
    std::fprintf(stderr, "report: %s\n", eval::build_report(a.output.report, "episodic evaluation").c_str());
}

}  // namespace

void add_eval_commands(CLI::App& app) {
  auto* ev = app.add_subcommand("eval", "Evaluate a model and baselines as in the paper (retrieval, PSNR)");
  ev->require_subcommand(1);

  auto ra = std::make_shared<RetrievalArgs>();
  auto* r = ev->add_subcommand(
      "retrieval",
      "Table I: precision of the first match and mAP@3 over seeded 80/20 memory/query folds, "
      "cosine and Euclidean, raw / class-mean PCA / PCA, with baselines");
  add_common(r, ra->eval, ra->output, false);
  r->add_option("--memory", ra->eval.memory,
                "Read the latents from this memory (SQLite file or postgresql:// connection string) instead "
                "of encoding");
  r->add_option("--folds", ra->eval.folds, "Random memory/query splits")->check(CLI::PositiveNumber);
  r->add_option("--memory-fraction", ra->eval.memory_fraction, "Share of each fold stored as memory")
      ->check(CLI::Range(0.01, 0.99));
  r->add_option("--top", ra->eval.top, "Matches scored per query (n of AP@n)")->check(CLI::PositiveNumber);
  r->add_option("--pca", ra->eval.pca,
                "Components K of the PCA variants (class-mean PCA is capped at classes - 1)")
      ->check(CLI::PositiveNumber);
  r->add_flag("--compat-map", ra->eval.compat_map,
              "Score AP with the original code's off-by-one formula (for comparison)");
  r->add_option(
      "--baselines", ra->eval.baselines,
      "\"all\" or a comma list of pixels, mean-frame, frame-diff, frame-diff-norm, sift-fv, stip-fv, lstm");
  r->add_option(
      "--baseline-data", ra->eval.baseline_data,
      "Dataset root (videos) the descriptor baselines also read, at --baseline-size: rows on the clips' own "
      "frames beside the rows on the model's input");
  r->add_option("--baseline-size", ra->eval.baseline_size, "Frame size WxH of the --baseline-data rows");
  r->add_option("--pixel-size", ra->eval.pixel_size,
                "Side of downsampled frames for pixel baselines and LSTM features")
      ->check(CLI::PositiveNumber);
  r->add_option("--fisher-k", ra->eval.fisher_k, "Gaussians in the Fisher-vector vocabularies")
      ->check(CLI::PositiveNumber);
  r->add_option("--fisher-pca", ra->eval.fisher_pca,
                "Reduce local descriptors to this size before the GMM (0 = keep)")
      ->check(CLI::NonNegativeNumber);
  r->add_option("--sift-dense-step", ra->eval.sift_dense_step,
                "Dense SIFT grid step in pixels (0 = detector)")
      ->check(CLI::NonNegativeNumber);
  r->add_option("--lstm-hidden", ra->eval.lstm_hidden, "Units per LSTM of the composite-LSTM baseline")
      ->check(CLI::PositiveNumber);
  r->add_option("--lstm-epochs", ra->eval.lstm_epochs, "Training epochs of the composite-LSTM baseline")
      ->check(CLI::PositiveNumber);
  r->add_option("--lstm-train-split", ra->eval.lstm_split, "Split the composite LSTM is trained on");
  r->add_option("--lstm-features", ra->eval.lstm_features,
                "Folder of per-clip .npy [frames, D] features (e.g. VGG/ResNet) for the composite LSTM "
                "instead of pixels");
  r->add_option("--cnn-features", ra->eval.cnn_features,
                "Folder of per-clip .npy [frames, D] features: adds their Fisher vectors as a row");
  r->callback([ra] { run_retrieval_command(*ra); });

  auto pa = std::make_shared<PsnrArgs>();
  auto* p = ev->add_subcommand(
      "psnr",
      "Fig. 7: PSNR per frame of the 5 reconstructed and 5 predicted frames, mean ± std, "
      "beside the mean-colour baseline; chart and example grids");
  add_common(p, pa->eval, pa->output, true);
  p->callback([pa] { run_psnr_command(*pa); });

  auto dir = std::make_shared<std::string>();
  auto title = std::make_shared<std::string>("episodic evaluation");
  auto* rep = app.add_subcommand("report",
                                 "Rebuild the HTML page (index.html) of a report folder from its sections");
  rep->add_option("dir", *dir, "Report folder (written by eval ... --report DIR)")->required();
  rep->add_option("--title", *title, "Page title");
  rep->callback([dir, title] { std::cout << eval::build_report(*dir, *title).string() << "\n"; });
}

}  // namespace episodic::cli

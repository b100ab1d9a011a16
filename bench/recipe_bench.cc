// recipe_bench — which training recipe makes the memory learn motion within a
// CPU budget? Trains every candidate for the same number of steps (--steps;
// --minutes is then a safety cap, and a candidate it cuts short is flagged),
// or for the same wall-clock minutes (--steps 0), on the same data, then
// scores each trained model on the validation split with the paper's
// retrieval protocol (P@1 and mAP@3, raw latents and class-mean PCA, 5 seeded
// folds) and with per-frame PSNR, beside the descriptor baselines and chance,
// in one table. The baselines are scored twice: on the model's input frames
// and on the clips' own frames at --baseline-size (decoded from --data).
//
//   build/bench/recipe_bench --data runs/real --cache runs/real-cache-small-32 \
//       --steps 1500 --minutes 20 --candidates motion-neighbours@1e-3,motion-label@1e-3 --out runs/recipe-bench
//
// A candidate is RECIPE[@LR][:PRESET] (preset default --preset). A candidate
// whose RUN_DIR (OUT/<candidate>) already holds model.pt is not retrained, so
// an interrupted bench continues where it stopped. The supervised peers
// (--peers: standardised frame differences + LDA, a small 3-D CNN; see
// eval/supervised_peers.h) learn the same training clips' labels for the
// same minutes as the longest candidate trained (or --peer-minutes), on the
// same threads, and stand in the table beside the recipes. Writes OUT/recipes.md,
// OUT/recipes.csv, OUT/recipes.json and OUT/recipes.png.
#include <CLI/CLI.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "util/parallel_for.h"
#include "eval/dataset_clip_set.h"
#include "eval/descriptor_baselines.h"
#include "eval/model_eval.h"
#include "eval/retrieval.h"
#include "eval/supervised_peers.h"
#include "model/checkpoint.h"
#include "train/recipe.h"
#include "train/trainer.h"
#include "util/error.h"
#include "util/file_util.h"
#include "viz/table.h"
#include "util/memory_tuning.h"
#include "util/strings.h"

namespace fs = std::filesystem;
using namespace episodic;
using json = nlohmann::ordered_json;

namespace {

struct Candidate {
  std::string label, recipe, preset;
  double lr = 0;
};

Candidate parse_candidate(const std::string& s, const std::string& default_preset, double default_lr) {
  Candidate c;
  c.label = s;
  std::string rest = s;
  c.preset = default_preset;
  if (auto p = rest.find(':'); p != std::string::npos) {
    c.preset = rest.substr(p + 1);
    rest = rest.substr(0, p);
  }
  c.lr = default_lr;
  if (auto p = rest.find('@'); p != std::string::npos) {
    try {
      c.lr = std::stod(rest.substr(p + 1));
    } catch (const std::exception&) {
      throw Error("candidate '" + s + "': the learning rate after '@' is not a number");
    }
    rest = rest.substr(0, p);
  }
  c.recipe = rest;
  make_recipe(c.recipe, OptimOptions{});  // unknown names fail before any training
  preset(c.preset);
  for (char& ch : c.label)
    if (ch == ':' || ch == '/') ch = '_';
  return c;
}

double mean_of(const std::vector<double>& v, size_t from, size_t n) {
  double s = 0;
  for (size_t i = from; i < from + n; ++i) s += v[i];
  return n ? s / static_cast<double>(n) : NAN;
}

std::string fmt(double v, int digits = 2) { return std::isfinite(v) ? fixed(v, digits) : "-"; }

// Horizontal bars, one per row, value written at the end of each bar.
void write_bar_chart(const std::vector<std::string>& names, const std::vector<double>& values,
                     const std::string& title, const fs::path& path) {
  const int row = 26, left = 300, width = 900, top = 40;
  cv::Mat img(top + row * static_cast<int>(names.size()) + 20, width, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(img, title, {10, 25}, cv::FONT_HERSHEY_SIMPLEX, 0.55, {0, 0, 0}, 1, cv::LINE_AA);
  const double scale = (width - left - 70) / 100.0;
  for (size_t i = 0; i < names.size(); ++i) {
    const int y = top + static_cast<int>(i) * row;
    std::string name = names[i];  // the Hershey fonts have no '²'
    for (size_t p; (p = name.find("\xC2\xB2")) != std::string::npos;) name.replace(p, 2, "^2");
    cv::putText(img, name, {10, y + 17}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1, cv::LINE_AA);
    const bool base = names[i].find(" raw") == std::string::npos &&
                      names[i].find(" cm-PCA") == std::string::npos;
    const int w = std::max(1, static_cast<int>(values[i] * scale));
    cv::rectangle(img, {left, y + 4}, {left + w, y + row - 4},
                  base ? cv::Scalar(160, 160, 160) : cv::Scalar(180, 110, 40), cv::FILLED);
    cv::putText(img, fmt(values[i], 1), {left + w + 6, y + 17}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1,
                cv::LINE_AA);
  }
  cv::imwrite(path.string(), img);
}

}  // namespace

int main(int argc, char** argv) {
  episodic::keep_freed_memory_for_reuse();  // as the episodic tool runs (util/memory_tuning.h)
  CLI::App app{"Train every candidate recipe for the same CPU budget and compare what the memory learned"};
  std::string data, cache, out = "runs/recipe-bench", preset_name = "cpu-64", candidates = "paper";
  double minutes = 8, lr = 1e-4;
  int64_t batch = 16, steps = 0;
  std::string baseline_size = "160x120", baselines = "frame-diff,pixels,sift-fv,stip-fv";
  int threads = 0, folds = 5;
  std::string peers = "lda,cnn3d";
  double peer_minutes = 0;
  app.add_option("--data", data, "Dataset folder (its validation split is the test set)")->required();
  app.add_option("--cache", cache, "Clip cache folder (built from --data when missing)");
  app.add_option("--out", out, "Bench folder: one run folder per candidate and the tables");
  app.add_option("--preset", preset_name, "Default model preset of the candidates");
  app.add_option("--candidates", candidates, "Comma list of RECIPE[@LR][:PRESET]");
  app.add_option("--minutes", minutes, "Training minutes per candidate (with --steps: the safety cap)")
      ->check(CLI::PositiveNumber);
  app.add_option("--steps", steps, "Training steps per candidate (0 = train for --minutes)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--baseline-size", baseline_size,
                 "Frame size WxH of the baselines on the clips' own frames");
  app.add_option("--baselines", baselines,
                 "Comma list of descriptor baselines (frame-diff, pixels, mean-frame, sift-fv, stip-fv)");
  app.add_option("--peers", peers,
                 "Comma list of supervised peers trained on the training labels (lda, cnn3d; '' = none)");
  app.add_option("--peer-minutes", peer_minutes,
                 "Training minutes of the 3-D CNN peer (0 = as long as the longest candidate trained)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--lr", lr, "Default learning rate")->check(CLI::PositiveNumber);
  app.add_option("--batch", batch, "Clips per step")->check(CLI::PositiveNumber);
  app.add_option("--folds", folds, "Retrieval folds")->check(CLI::PositiveNumber);
  app.add_option("--threads", threads, "Torch threads (0 = number of cores, as episodic)");
  CLI11_PARSE(app, argc, argv);
  try {
    torch::set_num_threads(resolve_threads(threads));
    std::vector<Candidate> cands;
    for (size_t a = 0, b; a <= candidates.size(); a = b + 1) {
      b = candidates.find(',', a);
      if (b == std::string::npos) b = candidates.size();
      if (b > a) cands.push_back(parse_candidate(candidates.substr(a, b - a), preset_name, lr));
    }
    fs::create_directories(out);

    viz::Table table;
    table.header = {"recipe",
                    "preset",
                    "lr",
                    "minutes",
                    "steps",
                    "clips seen",
                    "clips/s",
                    "P@1 raw",
                    "mAP@3 raw",
                    "P@1 class-mean PCA",
                    "mAP@3 class-mean PCA",
                    "PSNR recon",
                    "PSNR pred",
                    "PSNR mean colour"};
    json doc;
    doc["minutes_per_candidate"] = minutes;
    doc["steps_per_candidate"] = steps;
    doc["data"] = data;
    doc["candidates"] = json::array();
    eval::RetrievalOptions ro;
    ro.top = 3;
    const eval::FoldOptions fo{folds, 0.8, 1};
    std::vector<std::string> bar_names;
    std::vector<double> bar_p1;
    int eval_size = -1;
    std::unique_ptr<eval::ClipSet> baseline_clips;
    fs::path baseline_cache;
    double longest_minutes = 0;

    for (const Candidate& c : cands) {
      const fs::path run = fs::path(out) / c.label;
      TrainOptions opt;
      opt.preset = c.preset;
      opt.recipe = c.recipe;
      opt.out = run;
      opt.batch = batch;
      opt.optim.lr = c.lr;
      opt.data.dataset = data;
      opt.data.cache = cache.empty() ? fs::path(out) / ("cache-" + c.preset) : fs::path(cache);
      opt.schedule.minutes = minutes;
      opt.schedule.steps = steps;
      opt.schedule.val_every = 100;
      opt.schedule.checkpoint_every = 100000;
      TrainSummary s;
      const fs::path summary_path = run / "bench-summary.json";
      json js;
      if (fs::exists(run / "model.pt") && fs::exists(summary_path)) {
        js = json::parse(read_file(summary_path));
        std::fprintf(stderr, "recipe_bench: %s already trained, reusing %s\n", c.label.c_str(), run.c_str());
      } else {
        if (fs::exists(run)) fs::remove_all(run);  // an interrupted run: start it again
        std::fprintf(stderr, "\nrecipe_bench: training %s (recipe %s, preset %s, lr %g) for %g minutes\n",
                     c.label.c_str(), c.recipe.c_str(), c.preset.c_str(), c.lr, minutes);
        s = train(opt);
        js["minutes"] = s.minutes;
        js["steps"] = s.final_step;
        js["time_capped"] = s.time_capped;
        js["clips_seen"] = s.final_step * batch;
        write_file_atomic(summary_path, js.dump(2) + "\n");
      }
      Checkpoint ck = load_checkpoint(run / "model.pt", torch::kCPU);
      const int size = static_cast<int>(ck.options.image_size());
      SampleOptions sample;
      sample.frames = static_cast<int>(ck.options.frames_in() + ck.options.frames_out());
      sample.height = sample.width = size;
      auto split = eval::open_labelled_split(opt.data.cache, "validation", sample, {});
      const std::vector<int> labels = split.set->labels();
      const auto fold_list = eval::make_folds(labels.size(), fo);
      eval::ModelEvalOptions mo;
      auto latents = std::make_shared<cv::Mat>(eval::encode_latents(ck.model, *split.set, mo));
      eval::Method m;
      m.name = c.label;
      m.variants = {eval::Variant::kRaw, eval::Variant::kClassMeanPca};
      m.describe = [latents](const eval::Fold&, int) { return *latents; };
      const auto rows = eval::evaluate_method(m, labels, fold_list, ro);
      const eval::PsnrResult pr = eval::evaluate_psnr(ck.model, *split.set, mo);
      const size_t fi = static_cast<size_t>(pr.frames_in), fo_n = static_cast<size_t>(pr.frames_out);
      const double recon = mean_of(pr.model.mean, 0, fi), pred = mean_of(pr.model.mean, fi, fo_n);
      const double base = mean_of(pr.baseline.mean, 0, fi + fo_n);
      const double mins = js["minutes"].get<double>();
      const int64_t seen = js["clips_seen"].get<int64_t>();
      const bool capped = js.value("time_capped", false);
      if (capped)
        std::fprintf(stderr,
                     "recipe_bench: WARNING: %s was cut short by the %g-minute cap at step %lld of %lld\n",
                     c.label.c_str(), minutes, static_cast<long long>(js["steps"].get<int64_t>()),
                     static_cast<long long>(steps));
      char lr_text[32];
      std::snprintf(lr_text, sizeof lr_text, "%g", c.lr);
      table.rows.push_back({c.recipe, c.preset, lr_text, fmt(mins, 1),
                            std::to_string(js["steps"].get<int64_t>()) + (capped ? " (cut by the cap)" : ""),
                            std::to_string(seen), fmt(seen / (mins * 60.0), 1),
                            eval::format_percent(rows[0].precision_first[0]),
                            eval::format_percent(rows[0].map[0]),
                            eval::format_percent(rows[1].precision_first[0]),
                            eval::format_percent(rows[1].map[0]), fmt(recon), fmt(pred), fmt(base)});
      json cj;
      cj["candidate"] = c.label;
      cj["recipe"] = c.recipe;
      cj["preset"] = c.preset;
      cj["lr"] = c.lr;
      cj["minutes"] = mins;
      cj["steps"] = js["steps"];
      cj["time_capped"] = capped;
      cj["clips_seen"] = seen;
      cj["p1_raw"] = rows[0].precision_first[0].mean;
      cj["p1_raw_std"] = rows[0].precision_first[0].std;
      cj["map3_raw"] = rows[0].map[0].mean;
      cj["p1_class_mean_pca"] = rows[1].precision_first[0].mean;
      cj["p1_class_mean_pca_std"] = rows[1].precision_first[0].std;
      cj["map3_class_mean_pca"] = rows[1].map[0].mean;
      cj["psnr_recon"] = recon;
      cj["psnr_pred"] = pred;
      cj["psnr_mean_colour"] = base;
      doc["candidates"].push_back(cj);
      bar_names.push_back(c.label + " raw");
      bar_p1.push_back(100 * rows[0].precision_first[0].mean);
      bar_names.push_back(c.label + " cm-PCA");
      bar_p1.push_back(100 * rows[1].precision_first[0].mean);
      longest_minutes = std::max(longest_minutes, mins);
      if (eval_size < 0 || size < eval_size) {
        eval_size = size;
        baseline_clips = std::move(split.set);
        baseline_cache = opt.data.cache;
      }
    }

    // Baselines and chance on the same validation clips: on the frames of
    // the smallest model's input, and on the clips' own frames at
    // --baseline-size decoded from --data (the same clips, matched by id).
    if (baseline_clips) {
      const std::vector<int> labels = baseline_clips->labels();
      const auto fold_list = eval::make_folds(labels.size(), fo);
      eval::BaselineOptions bo;
      for (size_t a = 0, b; a <= baselines.size(); a = b + 1) {
        b = baselines.find(',', a);
        if (b == std::string::npos) b = baselines.size();
        if (b > a) bo.names.push_back(baselines.substr(a, b - a));
      }
      int bw = 0, bh = 0;
      char x = 0;
      if (std::sscanf(baseline_size.c_str(), "%d%c%d", &bw, &x, &bh) != 3 || bw <= 0 || bh <= 0)
        throw Error("--baseline-size must be WxH, got '" + baseline_size + "'");
      SampleOptions src_sample;
      src_sample.frames = 10;
      src_sample.width = bw, src_sample.height = bh;
      auto src = eval::open_labelled_split(data, "validation", src_sample, {});
      std::map<std::string, size_t> by_id;
      for (size_t i = 0; i < src.set->size(); ++i) by_id[src.set->id(i)] = i;
      std::vector<size_t> order;
      for (size_t i = 0; i < baseline_clips->size(); ++i) {
        auto it = by_id.find(baseline_clips->id(i));
        if (it == by_id.end())
          throw Error("--data has no clip '" + baseline_clips->id(i) + "' of the cache's validation split");
        order.push_back(it->second);
      }
      eval::ClipSubset source_clips(*src.set, order);
      const std::string model_label = " (model input " + std::to_string(eval_size) + "x" +
                                      std::to_string(eval_size) + ")";
      const std::string source_label = " (source frames " + std::to_string(bw) + "x" + std::to_string(bh) +
                                       ")";
      std::vector<eval::Method> methods;
      for (auto& m : eval::descriptor_baselines(*baseline_clips, bo)) {
        m.name += model_label;
        methods.push_back(std::move(m));
      }
      for (auto& m : eval::descriptor_baselines(source_clips, bo)) {
        m.name += source_label;
        methods.push_back(std::move(m));
      }
      for (const auto& m : methods) {
        auto rows = eval::evaluate_method(m, labels, fold_list, ro);
        table.rows.push_back({m.name, "-", "-", "-", "-", "-", "-",
                              eval::format_percent(rows[0].precision_first[0]),
                              eval::format_percent(rows[0].map[0]), "-", "-", "-", "-", "-"});
        json bj;
        bj["method"] = m.name;
        bj["p1"] = rows[0].precision_first[0].mean;
        bj["p1_std"] = rows[0].precision_first[0].std;
        bj["map3"] = rows[0].map[0].mean;
        doc["baselines"].push_back(bj);
        bar_names.push_back(m.name);
        bar_p1.push_back(100 * rows[0].precision_first[0].mean);
        if (m.name.rfind("frame differences", 0) == 0) {
          bar_names.push_back("target: " + m.name + " + 10");
          bar_p1.push_back(100 * rows[0].precision_first[0].mean + 10);
        }
      }
      // The supervised peers: the training clips of the same cache, their labels.
      if (!peers.empty()) {
        SampleOptions peer_sample;
        peer_sample.frames = 10;
        peer_sample.height = peer_sample.width = eval_size;
        auto train_split = eval::open_labelled_split(baseline_cache, "train", peer_sample, {});
        eval::PeerOptions po;
        po.minutes = peer_minutes > 0 ? peer_minutes : longest_minutes;
        for (size_t a = 0, b; a <= peers.size(); a = b + 1) {
          b = peers.find(',', a);
          if (b == std::string::npos) b = peers.size();
          const std::string name = peers.substr(a, b - a);
          if (name.empty()) continue;
          eval::Method m;
          std::string mins = "-", steps_text = "-", seen_text = "-", rate = "-";
          if (name == "lda") {
            m = eval::lda_peer(*train_split.set, *baseline_clips, po);
            mins = fmt(m.setup_seconds / 60.0, 1);
          } else if (name == "cnn3d") {
            std::fprintf(stderr, "\nrecipe_bench: training the 3-D CNN peer for %g minutes\n", po.minutes);
            eval::PeerRun run = eval::cnn3d_peer(*train_split.set, *baseline_clips, po);
            m = std::move(run.method);
            mins = fmt(run.minutes, 1);
            steps_text = std::to_string(run.steps);
            seen_text = std::to_string(run.steps * po.batch);
            rate = fmt(run.steps * po.batch / (run.minutes * 60.0), 1);
          } else {
            throw Error("--peers: unknown peer '" + name + "' (lda, cnn3d)");
          }
          m.name += model_label;
          auto rows = eval::evaluate_method(m, labels, fold_list, ro);
          table.rows.push_back({m.name, "-", "-", mins, steps_text, seen_text, rate,
                                eval::format_percent(rows[0].precision_first[0]),
                                eval::format_percent(rows[0].map[0]), "-", "-", "-", "-", "-"});
          json pj;
          pj["peer"] = name;
          pj["method"] = m.name;
          pj["note"] = m.note;
          pj["minutes"] = mins;
          pj["p1"] = rows[0].precision_first[0].mean;
          pj["p1_std"] = rows[0].precision_first[0].std;
          pj["map3"] = rows[0].map[0].mean;
          doc["peers"].push_back(pj);
          bar_names.push_back(m.name);
          bar_p1.push_back(100 * rows[0].precision_first[0].mean);
          std::fprintf(stderr, "recipe_bench: %s: %s\n", m.name.c_str(), m.note.c_str());
        }
      }
      const auto chance = eval::chance_level(labels, fold_list, ro);
      table.rows.push_back({"chance", "-", "-", "-", "-", "-", "-",
                            eval::format_percent(chance.precision_first), eval::format_percent(chance.map),
                            "-", "-", "-", "-", "-"});
      doc["chance"]["p1"] = chance.precision_first.mean;
      doc["chance"]["map3"] = chance.map.mean;
      bar_names.push_back("chance");
      bar_p1.push_back(100 * chance.precision_first.mean);
    }

    const std::string budget = steps > 0 ? std::to_string(steps) + " steps each (cap " + fmt(minutes, 1) +
                                               " minutes)"
                                         : fmt(minutes, 1) + " minutes each";
    const std::string md = "Training recipes, " + budget + "; P@1 and mAP@3 (cosine, %, mean ± std over " +
                           std::to_string(folds) +
                           " folds) and PSNR (dB, mean over frame positions) on the validation split of " +
                           data + ".\n\n" + table.to_markdown();
    std::cout << md;
    write_file_atomic(fs::path(out) / "recipes.md", md);
    write_file_atomic(fs::path(out) / "recipes.csv", table.to_csv());
    write_file_atomic(fs::path(out) / "recipes.json", doc.dump(2) + "\n");
    write_bar_chart(bar_names, bar_p1,
                    "P@1 (cosine, %) on the validation split, " + budget + " of training per recipe",
                    fs::path(out) / "recipes.png");
    std::fprintf(stderr, "tables in %s (recipes.md, recipes.csv, recipes.json, recipes.png)\n", out.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "recipe_bench: %s\n", e.what());
    return 1;
  }
  return 0;
}

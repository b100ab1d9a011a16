// `episodic eval retrieval|psnr` and `episodic report`: the paper's evaluation.
//
//   episodic eval retrieval --model run/ckpt.pt --data cache/synth-64 --baselines all --report runs/x/report
//   episodic eval psnr --model run/ckpt.pt --data cache/synth-64 --report runs/x/report
//   episodic report runs/x/report
//
// Design and file formats: docs/evaluation.md.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include "apps/episodic/commands.h"
#include "eval/composite_lstm.h"
#include "eval/dataset_clip_set.h"
#include "eval/descriptor_baselines.h"
#include "eval/npy_reader.h"
#include "eval/parallel.h"
#include "eval/psnr_run.h"
#include "eval/report.h"
#include "eval/retrieval_run.h"
#include "memory/memory_store.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/progress.h"
#include "eval/model_eval.h"
#include "model/checkpoint.h"

namespace episodic::cli {
namespace {

namespace fs = std::filesystem;
using eval::ClipSet;
using eval::Method;
using eval::Variant;

struct CommonArgs {
  std::string model, data, split = "validation", out, report, device = "cpu", format = "auto";
  int size = 64;         // frame size when decoding without a model
  int max_clips = 0;     // 0 = all
  uint64_t seed = 1;
  int batch = 16;
  bool json = false;
};

struct RetrievalArgs : CommonArgs {
  std::string memory, baselines, lstm_split = "train", lstm_features, cnn_features;
  int folds = 5, top = 3, pca = 200;
  double memory_fraction = 0.8;
  bool compat_map = false;
  int pixel_size = 16, fisher_k = 32, fisher_pca = 64, sift_dense_step = 0;
  int lstm_hidden = 256, lstm_epochs = 30;
  /// Descriptor baselines also on the clips' own frames: a dataset root, read
  /// at baseline_size (WxH).
  std::string baseline_data, baseline_size = "160x120";
};

// "WxH" or "N" → (width, height).
std::pair<int, int> parse_wxh(const std::string& s, const char* option) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(s.c_str(), "%d%c%d%c", &w, &x, &h, &extra) == 3 && (x == 'x' || x == 'X') && w > 0 && h > 0)
    return {w, h};
  if (std::sscanf(s.c_str(), "%d%c", &w, &extra) == 1 && w > 0) return {w, w};
  throw Error(std::string(option) + " must be WxH or N (pixels), got '" + s + "'");
}

void add_common(CLI::App* c, CommonArgs& a, bool model_required) {
  auto* m = c->add_option("--model", a.model, "Checkpoint of the trained network (episodic train)");
  if (model_required) m->required();
  c->add_option("--data", a.data, "Clip cache folder (dataset cache) or dataset root");
  c->add_option("--split", a.split, "Labelled split to evaluate (\"\" = every clip)");
  c->add_option("--format", a.format, "Dataset layout when --data is a dataset root");
  c->add_option("--size", a.size, "Frame size when decoding videos without a model")->check(CLI::PositiveNumber);
  c->add_option("--max-clips", a.max_clips, "Evaluate a seeded random subset of this many clips (0 = all)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--seed", a.seed, "Seed of folds, subsets and baseline training");
  c->add_option("--batch", a.batch, "Clips per forward pass")->check(CLI::PositiveNumber);
  c->add_option("--device", a.device, "cpu or cuda[:N]");
  c->add_option("--out", a.out, "Folder for the result files (default runs/eval)");
  c->add_option("--report", a.report, "Write the results into this folder and (re)build its index.html");
  c->add_flag("--json", a.json, "Print the results as JSON instead of a Markdown table");
}

fs::path output_dir(const CommonArgs& a) {
  if (!a.report.empty() && !a.out.empty() && fs::weakly_canonical(a.report) != fs::weakly_canonical(a.out))
    throw Error("--out '" + a.out + "' and --report '" + a.report + "' differ; a report lives beside its results, give one folder");
  if (!a.report.empty()) return a.report;
  return a.out.empty() ? fs::path("runs/eval") : fs::path(a.out);
}

torch::Device parse_device(const std::string& s) {
  try {
    torch::Device d(s);
    if (d.is_cuda() && !torch::cuda::is_available()) throw Error("--device " + s + ": CUDA is not available in this build or machine");
    return d;
  } catch (const c10::Error&) {
    throw Error("--device '" + s + "': expected cpu or cuda[:N]");
  }
}

// A seeded random subset of a clip set, in the set's order.
std::unique_ptr<ClipSet> subset(const ClipSet& set, int max_clips, uint64_t seed) {
  std::vector<size_t> idx(set.size());
  for (size_t i = 0; i < idx.size(); ++i) idx[i] = i;
  if (max_clips > 0 && static_cast<size_t>(max_clips) < idx.size()) {
    std::mt19937_64 rng(seed);
    auto next = [](void* s) -> uint64_t { return (*static_cast<std::mt19937_64*>(s))(); };
    for (size_t i = 0; i < static_cast<size_t>(max_clips); ++i)
      std::swap(idx[i], idx[i + eval::uniform_below(idx.size() - i, next, &rng)]);
    idx.resize(static_cast<size_t>(max_clips));
    std::sort(idx.begin(), idx.end());
  }
  return std::make_unique<eval::ClipSubset>(set, std::move(idx));
}

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

// Per-frame features of a clip for the composite LSTM: downsampled pixels,
// or the user's .npy file.
cv::Mat frame_features(const ClipSet& set, size_t i, const RetrievalArgs& a) {
  if (!a.lstm_features.empty()) return eval::read_feature_file(a.lstm_features, set.id(i));
  const Clip clip = set.read(i);
  eval::PixelOptions po;
  po.size = a.pixel_size;
  po.frames_in = clip.frames;
  const auto frames = eval::downsampled_frames(clip, po);
  cv::Mat m(static_cast<int>(frames.size()), static_cast<int>(frames[0].size()), CV_32F);
  for (size_t t = 0; t < frames.size(); ++t) std::copy(frames[t].begin(), frames[t].end(), m.ptr<float>(static_cast<int>(t)));
  return m;
}

eval::FeatureSequences all_frame_features(const ClipSet& set, const RetrievalArgs& a, const std::string& what) {
  eval::FeatureSequences out(set.size());
  Progress bar(what, static_cast<int64_t>(set.size()), "clips");
  eval::parallel_for(set.size(), global_options().threads, [&](size_t i) {
    out[i] = frame_features(set, i, a);
    bar.advance(1);
  });
  bar.finish();
  return out;
}

Method lstm_method(const ClipSet& eval_set, const RetrievalArgs& a, const torch::Device& device) {
  const auto t0 = std::chrono::steady_clock::now();
  DatasetOptions dopt;
  dopt.format = a.format;
  SampleOptions sample;
  sample.frames = 10;
  sample.height = sample.width = a.size;
  auto train_split = eval::open_labelled_split(a.data, a.lstm_split, sample, dopt);
  auto train_set = subset(*train_split.set, a.max_clips, a.seed + 1);
  const auto train = all_frame_features(*train_set, a, "LSTM features (" + a.lstm_split + ")");
  const auto evalf = all_frame_features(eval_set, a, "LSTM features (" + a.split + ")");
  eval::CompositeLstmOptions lo;
  lo.hidden(a.lstm_hidden).epochs(a.lstm_epochs).seed(a.seed).device(device);
  torch::manual_seed(a.seed);
  eval::CompositeLstm net(evalf.empty() ? 1 : evalf[0].cols, lo);
  const double loss = eval::train_composite_lstm(net, train, lo);
  auto desc = std::make_shared<cv::Mat>(eval::lstm_descriptors(net, evalf, lo));
  Method m;
  m.name = "composite LSTM (Srivastava 2015)";
  m.variants = {Variant::kRaw, Variant::kPca};
  m.setup_seconds = seconds_since(t0);
  char note[200];
  std::snprintf(note, sizeof note, "%s features, hidden %d, %d epochs on %zu %s clips, final loss %.4f",
                a.lstm_features.empty() ? ("pixels " + std::to_string(a.pixel_size) + "²").c_str() : "user",
                a.lstm_hidden, a.lstm_epochs, train.size(), a.lstm_split.c_str(), loss);
  m.note = note;
  m.describe = [desc](const eval::Fold&, int) { return *desc; };
  return m;
}

Method cnn_fisher_method(const ClipSet& set, const RetrievalArgs& a, const eval::FisherOptions& fo) {
  const auto t0 = std::chrono::steady_clock::now();
  auto locals = std::make_shared<std::vector<cv::Mat>>(set.size());
  for (size_t i = 0; i < set.size(); ++i) {
    cv::Mat f = eval::read_feature_file(a.cnn_features, set.id(i));
    (*locals)[i] = f.rowRange(0, std::min(f.rows, 5)).clone();  // the input frames
  }
  return eval::fisher_method_from_locals("CNN Fisher vectors (user features)", locals, fo, global_options().threads,
                                         seconds_since(t0), "per-frame features from " + a.cnn_features);
}

void print_table(const viz::Table& t, const eval::ChanceLevel& c, int top) {
  std::cout << t.to_markdown();
  std::printf("\nchance level (class prior): P@1 %.2f %%, mAP@%d %.2f %%\n", 100 * c.precision_first.mean, top,
              100 * c.map.mean);
}

void run_retrieval_command(const RetrievalArgs& a) {
  if (a.model.empty() && a.memory.empty() && a.baselines.empty())
    throw Error("nothing to evaluate: give --model (with --data), --memory, or --baselines");
  if (a.data.empty() && (!a.model.empty() || !a.baselines.empty()))
    throw Error("--data is required with --model or --baselines");
  const fs::path out = output_dir(a);
  const torch::Device device = parse_device(a.device);

  std::vector<Method> methods;
  std::vector<std::string> structure_of;
  std::vector<int> labels;
  std::vector<std::string> classes;
  std::string description;
  std::unique_ptr<ClipSet> clips;
  eval::LabelledSplit split;
  int sample_size = a.size;

  std::optional<Checkpoint> ckpt;
  if (!a.model.empty()) {
    ckpt = load_checkpoint(a.model, device);
    sample_size = static_cast<int>(ckpt->options.image_size());
  }

  if (!a.data.empty()) {
    SampleOptions sample;
    sample.frames = 10;
    sample.height = sample.width = sample_size;
    DatasetOptions dopt;
    dopt.format = a.format;
    split = eval::open_labelled_split(a.data, a.split, sample, dopt);
    clips = subset(*split.set, a.max_clips, a.seed);
    description = split.description + (a.max_clips > 0 ? " (random subset of " + std::to_string(clips->size()) + ")" : "");
    labels = clips->labels();
    classes = clips->classes();
  }

  if (!a.memory.empty()) {
    // Latents from a memory: labelled episodes, classes by name.
    MemoryStore::Options so;
    so.read_only = true;
    MemoryStore store = MemoryStore::open(a.memory, so);
    const LatentTable t = store.latents();
    const auto episodes = store.list();
    std::map<int64_t, std::string> clip_of;
    for (const auto& e : episodes) clip_of[e.id] = e.clip_id;
    std::vector<size_t> rows;
    for (size_t i = 0; i < t.ids.size(); ++i)
      if (!t.labels[i].empty()) rows.push_back(i);
    if (rows.size() < 2) throw Error("memory '" + a.memory + "': fewer than 2 labelled episodes");
    const int64_t dim = static_cast<int64_t>(t.data.size() / std::max<size_t>(1, t.ids.size()));
    auto latents = std::make_shared<cv::Mat>(static_cast<int>(rows.size()), static_cast<int>(dim), CV_32F);
    for (size_t r = 0; r < rows.size(); ++r)
      std::copy(t.data.begin() + rows[r] * dim, t.data.begin() + (rows[r] + 1) * dim, latents->ptr<float>(static_cast<int>(r)));
    if (clips) {
      // Baselines need the same clips: match episodes to --data by clip id.
      std::map<std::string, size_t> by_id;
      for (size_t i = 0; i < clips->size(); ++i) by_id[clips->id(i)] = i;
      std::vector<size_t> order;
      for (size_t r : rows) {
        auto it = by_id.find(clip_of[t.ids[r]]);
        if (it == by_id.end())
          throw Error("memory '" + a.memory + "': episode " + std::to_string(t.ids[r]) + " (clip '" + clip_of[t.ids[r]] +
                      "') is not among the clips of --data " + a.data + " split '" + a.split + "'");
        order.push_back(it->second);
      }
      clips = std::make_unique<eval::ClipSubset>(*clips, order);
      labels = clips->labels();
    } else {
      std::set<std::string> names;
      for (size_t r : rows) names.insert(t.labels[r]);
      classes.assign(names.begin(), names.end());
      labels.clear();
      for (size_t r : rows)
        labels.push_back(static_cast<int>(std::lower_bound(classes.begin(), classes.end(), t.labels[r]) - classes.begin()));
      description = "memory '" + a.memory + "': " + std::to_string(rows.size()) + " labelled episodes";
    }
    Method m;
    m.name = "Deep Episodic Memory (memory latents)";
    m.variants = {Variant::kRaw, Variant::kClassMeanPca, Variant::kPca};
    m.describe = [latents](const eval::Fold&, int) { return *latents; };
    m.note = "latents read from " + a.memory;
    structure_of.push_back(m.name);
    methods.push_back(std::move(m));
  }
  else if (ckpt) {
    const auto t0 = std::chrono::steady_clock::now();
    eval::ModelEvalOptions mo;
    mo.batch_size = a.batch;
    mo.device = device;
    int64_t resized = 0;
    auto latents = std::make_shared<cv::Mat>(eval::encode_latents(ckpt->model, *clips, mo, &resized));
    Method m;
    m.name = "Deep Episodic Memory";
    m.variants = {Variant::kRaw, Variant::kClassMeanPca, Variant::kPca};
    m.setup_seconds = seconds_since(t0);
    m.note = "model " + ckpt->options.name() + " (" + a.model + ")" +
             (resized ? ", " + std::to_string(resized) + " clips resized" : "");
    m.describe = [latents](const eval::Fold&, int) { return *latents; };
    structure_of.push_back(m.name);
    methods.push_back(std::move(m));
  }

  if (!a.baselines.empty()) {
    std::vector<std::string> names = a.baselines == "all" ? eval::descriptor_baseline_names() : split_list(a.baselines);
    if (a.baselines == "all") names.push_back("lstm");
    const bool lstm = std::find(names.begin(), names.end(), "lstm") != names.end();
    names.erase(std::remove(names.begin(), names.end(), "lstm"), names.end());
    eval::BaselineOptions bo;
    bo.names = names;
    bo.pixel.size = a.pixel_size;
    bo.fisher.components = a.fisher_k;
    bo.fisher.descriptor_pca = a.fisher_pca;
    bo.fisher.seed = a.seed;
    bo.sift.dense_step = a.sift_dense_step;
    bo.threads = global_options().threads;
    if (!names.empty()) {
      // With --baseline-data, every descriptor row is labelled by the frames
      // it read: the model's input, and the clips' own frames at their own
      // resolution (as the paper computed them on the source videos).
      const std::string at_model = a.baseline_data.empty() ? ""
          : ", model input " + std::to_string(sample_size) + "x" + std::to_string(sample_size);
      for (auto& m : eval::descriptor_baselines(*clips, bo)) {
        m.name += at_model.empty() ? "" : " (" + at_model.substr(2) + ")";
        methods.push_back(std::move(m));
      }
      if (!a.baseline_data.empty()) {
        const auto [bw, bh] = parse_wxh(a.baseline_size, "--baseline-size");
        SampleOptions sample;
        sample.frames = 10;
        sample.width = bw, sample.height = bh;
        DatasetOptions dopt;
        dopt.format = a.format;
        eval::LabelledSplit src = eval::open_labelled_split(a.baseline_data, a.split, sample, dopt);
        // The same clips in the same order as the model's rows, matched by id.
        std::map<std::string, size_t> by_id;
        for (size_t i = 0; i < src.set->size(); ++i) by_id[src.set->id(i)] = i;
        std::vector<size_t> order;
        for (size_t i = 0; i < clips->size(); ++i) {
          auto it = by_id.find(clips->id(i));
          if (it == by_id.end())
            throw Error("--baseline-data '" + a.baseline_data + "' has no clip '" + clips->id(i) + "' of --data " +
                        a.data + " split '" + a.split + "' (give the dataset the cache was built from)");
          order.push_back(it->second);
        }
        eval::ClipSubset same(*src.set, order);
        for (auto& m : eval::descriptor_baselines(same, bo)) {
          m.name += " (source frames " + std::to_string(bw) + "x" + std::to_string(bh) + ")";
          methods.push_back(std::move(m));
        }
      }
    }
    if (lstm) methods.push_back(lstm_method(*clips, a, device));
    if (!a.cnn_features.empty()) methods.push_back(cnn_fisher_method(*clips, a, bo.fisher));
  }

  eval::RetrievalRunOptions ro;
  ro.folds = {a.folds, a.memory_fraction, a.seed};
  ro.retrieval.top = a.top;
  ro.retrieval.compat_map = a.compat_map;
  ro.retrieval.pca_components = a.pca;
  ro.out_dir = out;
  ro.data_description = description;
  ro.structure_of = structure_of;
  const auto res = eval::run_retrieval(methods, labels, classes, ro);
  if (a.json) {
    std::cout << eval::retrieval_json(res, ro);
  } else {
    print_table(res.table, res.chance, a.top);
    if (!res.structure.empty()) std::cout << "\nlatent structure (mean cosine similarity)\n" << res.structure_table.to_markdown();
  }
  for (const auto& f : res.failures) std::fprintf(stderr, "episodic eval retrieval: warning: %s\n", f.c_str());
  std::fprintf(stderr, "results in %s (retrieval.md, retrieval.csv, retrieval.json)\n", out.c_str());
  if (!a.report.empty()) std::fprintf(stderr, "report: %s\n", eval::build_report(a.report, "episodic evaluation").c_str());
}

void run_psnr_command(const CommonArgs& a) {
  if (a.data.empty()) throw Error("--data is required");
  const fs::path out = output_dir(a);
  const torch::Device device = parse_device(a.device);
  Checkpoint ckpt = load_checkpoint(a.model, device);
  SampleOptions sample;
  sample.frames = static_cast<int>(ckpt.options.frames_in() + ckpt.options.frames_out());
  sample.height = sample.width = static_cast<int>(ckpt.options.image_size());
  DatasetOptions dopt;
  dopt.format = a.format;
  auto split = eval::open_labelled_split(a.data, a.split, sample, dopt);
  auto clips = subset(*split.set, a.max_clips, a.seed);
  eval::ModelEvalOptions mo;
  mo.batch_size = a.batch;
  mo.device = device;
  const eval::PsnrResult r = eval::evaluate_psnr(ckpt.model, *clips, mo);
  const auto table = eval::write_psnr_outputs(r, out, split.description);
  if (a.json) std::cout << read_file(out / "psnr.json");
  else std::cout << table.to_markdown();
  std::fprintf(stderr, "results in %s (psnr.md, psnr.csv, psnr.json, psnr.png, psnr_examples.png)\n", out.c_str());
  if (!a.report.empty()) std::fprintf(stderr, "report: %s\n", eval::build_report(a.report, "episodic evaluation").c_str());
}

}  // namespace

void add_eval_commands(CLI::App& app) {
  auto* ev = app.add_subcommand("eval", "Evaluate a model and baselines as in the paper (retrieval, PSNR)");
  ev->require_subcommand(1);

  auto ra = std::make_shared<RetrievalArgs>();
  auto* r = ev->add_subcommand("retrieval",
                               "Table I: precision of the first match and mAP@3 over seeded 80/20 memory/query folds, "
                               "cosine and Euclidean, raw / class-mean PCA / PCA, with baselines");
  add_common(r, *ra, false);
  r->add_option("--memory", ra->memory, "Read the latents from this memory database instead of encoding");
  r->add_option("--folds", ra->folds, "Random memory/query splits")->check(CLI::PositiveNumber);
  r->add_option("--memory-fraction", ra->memory_fraction, "Share of each fold stored as memory")->check(CLI::Range(0.01, 0.99));
  r->add_option("--top", ra->top, "Matches scored per query (n of AP@n)")->check(CLI::PositiveNumber);
  r->add_option("--pca", ra->pca, "Components K of the PCA variants (class-mean PCA is capped at classes - 1)")
      ->check(CLI::PositiveNumber);
  r->add_flag("--compat-map", ra->compat_map, "Score AP with the original code's off-by-one formula (for comparison)");
  r->add_option("--baselines", ra->baselines,
                "\"all\" or a comma list of pixels, mean-frame, frame-diff, sift-fv, stip-fv, lstm");
  r->add_option("--baseline-data", ra->baseline_data,
                "Dataset root (videos) the descriptor baselines also read, at --baseline-size: rows on the clips' own "
                "frames beside the rows on the model's input");
  r->add_option("--baseline-size", ra->baseline_size, "Frame size WxH of the --baseline-data rows");
  r->add_option("--pixel-size", ra->pixel_size, "Side of downsampled frames for pixel baselines and LSTM features")
      ->check(CLI::PositiveNumber);
  r->add_option("--fisher-k", ra->fisher_k, "Gaussians in the Fisher-vector vocabularies")->check(CLI::PositiveNumber);
  r->add_option("--fisher-pca", ra->fisher_pca, "Reduce local descriptors to this size before the GMM (0 = keep)")
      ->check(CLI::NonNegativeNumber);
  r->add_option("--sift-dense-step", ra->sift_dense_step, "Dense SIFT grid step in pixels (0 = detector)")
      ->check(CLI::NonNegativeNumber);
  r->add_option("--lstm-hidden", ra->lstm_hidden, "Units per LSTM of the composite-LSTM baseline")->check(CLI::PositiveNumber);
  r->add_option("--lstm-epochs", ra->lstm_epochs, "Training epochs of the composite-LSTM baseline")->check(CLI::PositiveNumber);
  r->add_option("--lstm-train-split", ra->lstm_split, "Split the composite LSTM is trained on");
  r->add_option("--lstm-features", ra->lstm_features,
                "Folder of per-clip .npy [frames, D] features (e.g. VGG/ResNet) for the composite LSTM instead of pixels");
  r->add_option("--cnn-features", ra->cnn_features,
                "Folder of per-clip .npy [frames, D] features: adds their Fisher vectors as a row");
  r->callback([ra] { run_retrieval_command(*ra); });

  auto pa = std::make_shared<CommonArgs>();
  auto* p = ev->add_subcommand("psnr",
                               "Fig. 7: PSNR per frame of the 5 reconstructed and 5 predicted frames, mean ± std, "
                               "beside the mean-colour baseline; chart and example grids");
  add_common(p, *pa, true);
  p->callback([pa] { run_psnr_command(*pa); });

  auto dir = std::make_shared<std::string>();
  auto title = std::make_shared<std::string>("episodic evaluation");
  auto* rep = app.add_subcommand("report", "Rebuild the HTML page (index.html) of a report folder from its sections");
  rep->add_option("dir", *dir, "Report folder (written by eval ... --report DIR)")->required();
  rep->add_option("--title", *title, "Page title");
  rep->callback([dir, title] { std::cout << eval::build_report(*dir, *title).string() << "\n"; });
}

}  // namespace episodic::cli

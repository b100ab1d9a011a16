#include "eval/evaluation.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include "eval/composite_lstm.h"
#include "eval/dataset_clip_set.h"
#include "eval/descriptor_baselines.h"
#include "eval/model_eval.h"
#include "eval/npy_reader.h"
#include "util/parallel_for.h"
#include "eval/psnr_run.h"
#include "memory/memory_store.h"
#include "model/checkpoint.h"
#include "model/device.h"
#include "util/error.h"
#include "util/progress.h"
#include "util/random.h"

namespace episodic::eval {
namespace {

namespace fs = std::filesystem;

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
cv::Mat frame_features(const ClipSet& set, size_t i, const RetrievalEvalOptions& a) {
  if (!a.lstm_features.empty()) return read_feature_file(a.lstm_features, set.id(i));
  const Clip clip = set.read(i);
  PixelOptions po;
  po.size = a.pixel_size;
  po.frames_in = clip.frames;
  const auto frames = downsampled_frames(clip, po);
  cv::Mat m(static_cast<int>(frames.size()), static_cast<int>(frames[0].size()), CV_32F);
  for (size_t t = 0; t < frames.size(); ++t)
    std::copy(frames[t].begin(), frames[t].end(), m.ptr<float>(static_cast<int>(t)));
  return m;
}

FeatureSequences all_frame_features(const ClipSet& set, const RetrievalEvalOptions& a,
                                    const std::string& what) {
  FeatureSequences out(set.size());
  Progress bar(what, static_cast<int64_t>(set.size()), "clips");
  parallel_for(set.size(), a.threads, [&](size_t i) {
    out[i] = frame_features(set, i, a);
    bar.advance(1);
  });
  bar.finish();
  return out;
}

Method lstm_method(const ClipSet& eval_set, const RetrievalEvalOptions& a, const torch::Device& device) {
  const auto t0 = std::chrono::steady_clock::now();
  DatasetOptions dopt;
  dopt.format = a.format;
  SampleOptions sample;
  sample.frames = 10;
  sample.height = sample.width = a.size;
  auto train_split = open_labelled_split(a.data, a.lstm_split, sample, dopt);
  auto train_set = random_subset(*train_split.set, a.max_clips, a.seed + 1);
  const auto train = all_frame_features(*train_set, a, "LSTM features (" + a.lstm_split + ")");
  const auto evalf = all_frame_features(eval_set, a, "LSTM features (" + a.split + ")");
  CompositeLstmOptions lo;
  lo.hidden(a.lstm_hidden).epochs(a.lstm_epochs).seed(a.seed).device(device);
  torch::manual_seed(a.seed);
  CompositeLstm net(evalf.empty() ? 1 : evalf[0].cols, lo);
  const double loss = train_composite_lstm(net, train, lo);
  auto desc = std::make_shared<cv::Mat>(lstm_descriptors(net, evalf, lo));
  Method m;
  m.name = "composite LSTM (Srivastava 2015)";
  m.variants = {Variant::kRaw, Variant::kPca};
  m.setup_seconds = seconds_since(t0);
  char note[200];
  std::snprintf(note, sizeof note, "%s features, hidden %d, %d epochs on %zu %s clips, final loss %.4f",
                a.lstm_features.empty() ? ("pixels " + std::to_string(a.pixel_size) + "²").c_str() : "user",
                a.lstm_hidden, a.lstm_epochs, train.size(), a.lstm_split.c_str(), loss);
  m.note = note;
  m.describe = [desc](const Fold&, int) { return *desc; };
  return m;
}

Method cnn_fisher_method(const ClipSet& set, const RetrievalEvalOptions& a, const FisherOptions& fo) {
  const auto t0 = std::chrono::steady_clock::now();
  auto locals = std::make_shared<std::vector<cv::Mat>>(set.size());
  for (size_t i = 0; i < set.size(); ++i) {
    cv::Mat f = read_feature_file(a.cnn_features, set.id(i));
    (*locals)[i] = f.rowRange(0, std::min(f.rows, 5)).clone();  // the input frames
  }
  return fisher_method_from_locals("CNN Fisher vectors (user features)", locals, fo, a.threads,
                                   seconds_since(t0), "per-frame features from " + a.cnn_features.string());
}

// What is scored: the methods and the clips' labels and classes.
struct Methods {
  std::vector<Method> methods;
  std::vector<std::string> structure_of;
  std::vector<int> labels;
  std::vector<std::string> classes;
  std::string description;
  std::unique_ptr<ClipSet> clips;
  std::vector<std::unique_ptr<ClipSet>> parents;  ///< sets that `clips` refers to
};

// The memory's labelled latents as a method; matched to `m.clips` by clip id
// when there are clips, else the classes are the memory's labels.
void add_memory_method(const RetrievalEvalOptions& a, Methods& m) {
  const std::string mem = redact_locator(a.memory.string());
  MemoryStore store = MemoryStore::open(a.memory, MemoryStore::read_only());
  const LatentTable t = store.latents();
  const auto episodes = store.list();
  std::map<int64_t, std::string> clip_of;
  for (const auto& e : episodes) clip_of[e.id] = e.clip_id;
  std::vector<size_t> rows;
  for (size_t i = 0; i < t.ids.size(); ++i)
    if (!t.labels[i].empty()) rows.push_back(i);
  if (rows.size() < 2) throw Error("memory '" + mem + "': fewer than 2 labelled episodes");
  const int64_t dim = static_cast<int64_t>(t.data.size() / std::max<size_t>(1, t.ids.size()));
  auto latents = std::make_shared<cv::Mat>(static_cast<int>(rows.size()), static_cast<int>(dim), CV_32F);
  for (size_t r = 0; r < rows.size(); ++r)
    std::copy(t.data.begin() + rows[r] * dim, t.data.begin() + (rows[r] + 1) * dim,
              latents->ptr<float>(static_cast<int>(r)));
  if (m.clips) {
    // Baselines need the same clips: match episodes to --data by clip id.
    std::map<std::string, size_t> by_id;
    for (size_t i = 0; i < m.clips->size(); ++i) by_id[m.clips->id(i)] = i;
    std::vector<size_t> order;
    for (size_t r : rows) {
      auto it = by_id.find(clip_of[t.ids[r]]);
      if (it == by_id.end())
        throw Error("memory '" + mem + "': episode " + std::to_string(t.ids[r]) + " (clip '" +
                    clip_of[t.ids[r]] + "') is not among the clips of --data " + a.data.string() +
                    " split '" + a.split + "'");
      order.push_back(it->second);
    }
    // The matched subset refers to the clips it was taken from: keep them.
    auto matched = std::make_unique<ClipSubset>(*m.clips, order);
    m.parents.push_back(std::move(m.clips));
    m.clips = std::move(matched);
    m.labels = m.clips->labels();
  } else {
    std::set<std::string> names;
    for (size_t r : rows) names.insert(t.labels[r]);
    m.classes.assign(names.begin(), names.end());
    m.labels.clear();
    for (size_t r : rows)
      m.labels.push_back(static_cast<int>(std::lower_bound(m.classes.begin(), m.classes.end(), t.labels[r]) -
                                          m.classes.begin()));
    m.description = "memory '" + mem + "': " + std::to_string(rows.size()) + " labelled episodes";
  }
  Method method;
  method.name = "Deep Episodic Memory (memory latents)";
  method.variants = {Variant::kRaw, Variant::kClassMeanPca, Variant::kPca};
  method.describe = [latents](const Fold&, int) { return *latents; };
  method.note = "latents read from " + mem;
  m.structure_of.push_back(method.name);
  m.methods.push_back(std::move(method));
}

// The model's latents of the clips as a method.
void add_model_method(const RetrievalEvalOptions& a, Checkpoint& ckpt, const torch::Device& device,
                      Methods& m) {
  const auto t0 = std::chrono::steady_clock::now();
  ModelEvalOptions mo;
  mo.batch_size = a.batch;
  mo.device = device;
  int64_t resized = 0;
  auto latents = std::make_shared<cv::Mat>(encode_latents(ckpt.model, *m.clips, mo, &resized));
  Method method;
  method.name = "Deep Episodic Memory";
  method.variants = {Variant::kRaw, Variant::kClassMeanPca, Variant::kPca};
  method.setup_seconds = seconds_since(t0);
  method.note = "model " + ckpt.options.name() + " (" + a.model.string() + ")" +
                (resized ? ", " + std::to_string(resized) + " clips resized" : "");
  method.describe = [latents](const Fold&, int) { return *latents; };
  m.structure_of.push_back(method.name);
  m.methods.push_back(std::move(method));
}

// "WxH" or "N" -> (width, height).
std::pair<int, int> parse_wxh(const std::string& s, const char* option) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(s.c_str(), "%d%c%d%c", &w, &x, &h, &extra) == 3 && (x == 'x' || x == 'X') && w > 0 && h > 0)
    return {w, h};
  if (std::sscanf(s.c_str(), "%d%c", &w, &extra) == 1 && w > 0) return {w, w};
  throw Error(std::string(option) + " must be WxH or N (pixels), got '" + s + "'");
}

// The descriptor baselines on the clips' own frames (a.baseline_data read at
// a.baseline_size), in the same order as `clips`, matched by clip id.
void add_source_frame_baselines(const RetrievalEvalOptions& a, const ClipSet& clips,
                                const BaselineOptions& bo, Methods& m) {
  const auto [bw, bh] = parse_wxh(a.baseline_size, "--baseline-size");
  SampleOptions sample;
  sample.frames = 10;
  sample.width = bw, sample.height = bh;
  DatasetOptions dopt;
  dopt.format = a.format;
  LabelledSplit src = open_labelled_split(a.baseline_data, a.split, sample, dopt);
  std::map<std::string, size_t> by_id;
  for (size_t i = 0; i < src.set->size(); ++i) by_id[src.set->id(i)] = i;
  std::vector<size_t> order;
  for (size_t i = 0; i < clips.size(); ++i) {
    auto it = by_id.find(clips.id(i));
    if (it == by_id.end())
      throw Error("--baseline-data '" + a.baseline_data.string() + "' has no clip '" + clips.id(i) +
                  "' of --data " + a.data.string() + " split '" + a.split +
                  "' (give the dataset the cache was built from)");
    order.push_back(it->second);
  }
  ClipSubset same(*src.set, order);
  for (auto& method : descriptor_baselines(same, bo)) {
    method.name += " (source frames " + std::to_string(bw) + "x" + std::to_string(bh) + ")";
    m.methods.push_back(std::move(method));
  }
}

void add_baselines(const RetrievalEvalOptions& a, int sample_size, const torch::Device& device, Methods& m) {
  std::vector<std::string> names = a.baselines == "all" ? descriptor_baseline_names()
                                                        : split_list(a.baselines);
  if (a.baselines == "all") names.push_back("lstm");
  const bool lstm = std::find(names.begin(), names.end(), "lstm") != names.end();
  names.erase(std::remove(names.begin(), names.end(), "lstm"), names.end());
  BaselineOptions bo;
  bo.names = names;
  bo.pixel.size = a.pixel_size;
  bo.fisher.components = a.fisher_k;
  bo.fisher.descriptor_pca = a.fisher_pca;
  bo.fisher.seed = a.seed;
  bo.sift.dense_step = a.sift_dense_step;
  bo.threads = a.threads;
  if (!names.empty()) {
    // With baseline_data, every descriptor row is labelled by the frames it
    // read: the model's input, and the clips' own frames at their own
    // resolution (as the paper computed them on the source videos).
    const std::string at_model = a.baseline_data.empty() ? ""
                                                         : " (model input " + std::to_string(sample_size) +
                                                               "x" + std::to_string(sample_size) + ")";
    for (auto& method : descriptor_baselines(*m.clips, bo)) {
      method.name += at_model;
      m.methods.push_back(std::move(method));
    }
    if (!a.baseline_data.empty()) add_source_frame_baselines(a, *m.clips, bo, m);
  }
  if (lstm) m.methods.push_back(lstm_method(*m.clips, a, device));
  if (!a.cnn_features.empty()) m.methods.push_back(cnn_fisher_method(*m.clips, a, bo.fisher));
}

}  // namespace

std::unique_ptr<ClipSet> random_subset(const ClipSet& set, int max_clips, uint64_t seed) {
  std::vector<size_t> idx(set.size());
  for (size_t i = 0; i < idx.size(); ++i) idx[i] = i;
  if (max_clips > 0 && static_cast<size_t>(max_clips) < idx.size()) {
    std::mt19937_64 rng(seed);
    sample_prefix(idx, static_cast<size_t>(max_clips), rng);
    idx.resize(static_cast<size_t>(max_clips));
    std::sort(idx.begin(), idx.end());
  }
  return std::make_unique<ClipSubset>(set, std::move(idx));
}

RetrievalEvaluation run_retrieval_evaluation(const RetrievalEvalOptions& a) {
  if (a.model.empty() && a.memory.empty() && a.baselines.empty())
    throw Error("nothing to evaluate: give --model (with --data), --memory, or --baselines");
  if (a.data.empty() && (!a.model.empty() || !a.baselines.empty()))
    throw Error("--data is required with --model or --baselines");
  const torch::Device device = parse_device(a.device);

  Methods m;
  int sample_size = a.size;
  std::optional<Checkpoint> ckpt;
  if (!a.model.empty()) {
    ckpt = load_checkpoint(a.model, device);
    sample_size = static_cast<int>(ckpt->options.image_size());
  }

  LabelledSplit split;
  if (!a.data.empty()) {
    SampleOptions sample;
    sample.frames = 10;
    sample.height = sample.width = sample_size;
    DatasetOptions dopt;
    dopt.format = a.format;
    split = open_labelled_split(a.data, a.split, sample, dopt);
    m.clips = random_subset(*split.set, a.max_clips, a.seed);
    m.description = split.description +
                    (a.max_clips > 0 ? " (random subset of " + std::to_string(m.clips->size()) + ")" : "");
    m.labels = m.clips->labels();
    m.classes = m.clips->classes();
  }

  if (!a.memory.empty()) add_memory_method(a, m);
  else if (ckpt) add_model_method(a, *ckpt, device, m);
  if (!a.baselines.empty()) add_baselines(a, sample_size, device, m);

  RetrievalEvaluation e;
  RetrievalRunOptions& ro = e.options;
  ro.folds = {a.folds, a.memory_fraction, a.seed};
  ro.retrieval.top = a.top;
  ro.retrieval.compat_map = a.compat_map;
  ro.retrieval.pca_components = a.pca;
  ro.out_dir = a.out_dir;
  ro.data_description = m.description;
  ro.structure_of = m.structure_of;
  e.result = run_retrieval(m.methods, m.labels, m.classes, ro);
  return e;
}

PsnrEvaluation run_psnr_evaluation(const PsnrEvalOptions& a) {
  if (a.data.empty()) throw Error("--data is required");
  const torch::Device device = parse_device(a.device);
  Checkpoint ckpt = load_checkpoint(a.model, device);
  SampleOptions sample;
  sample.frames = static_cast<int>(ckpt.options.frames_in() + ckpt.options.frames_out());
  sample.height = sample.width = static_cast<int>(ckpt.options.image_size());
  DatasetOptions dopt;
  dopt.format = a.format;
  auto split = open_labelled_split(a.data, a.split, sample, dopt);
  auto clips = random_subset(*split.set, a.max_clips, a.seed);
  ModelEvalOptions mo;
  mo.batch_size = a.batch;
  mo.device = device;
  PsnrEvaluation e;
  e.result = evaluate_psnr(ckpt.model, *clips, mo);
  e.data_description = split.description;
  e.table = write_psnr_outputs(e.result, a.out_dir, split.description);
  return e;
}

}  // namespace episodic::eval

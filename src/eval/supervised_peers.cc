// episodic/eval/supervised_peers.cc — see supervised_peers.h.
#include "eval/supervised_peers.h"

#include <torch/torch.h>

#include <opencv2/core.hpp>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <set>

#include "eval/pixel_baselines.h"
#include "model/clip_tensor.h"
#include "model/composite_model.h"
#include "util/error.h"
#include "util/parallel_for.h"
#include "util/progress.h"
#include "util/random.h"

namespace episodic::eval {
namespace {

// The classes of the training clips, in increasing order (at least two).
std::vector<int> training_classes(const ClipSet& train) {
  std::set<int> seen;
  for (size_t i = 0; i < train.size(); ++i) seen.insert(train.label(i));
  if (seen.size() < 2)
    throw Error("a supervised peer needs at least two classes in the training clips, found " +
                std::to_string(seen.size()));
  return {seen.begin(), seen.end()};
}

void check_frames(const Clip& clip, const ClipSet& set, size_t i, int frames_in) {
  if (clip.frames < frames_in)
    throw Error("clip '" + set.id(i) + "' has " + std::to_string(clip.frames) + " frames; the peers read " +
                std::to_string(frames_in));
}

cv::Mat norm_differences(const ClipSet& set, const PeerOptions& opt) {
  PixelOptions po;
  po.size = opt.size;
  po.frames_in = opt.frames_in;
  std::vector<std::vector<float>> rows(set.size());
  parallel_for(set.size(), 0, [&](size_t i) {
    const Clip clip = set.read(i);
    check_frames(clip, set, i, opt.frames_in);
    rows[i] = pixel_descriptor(clip, PixelDescriptor::kNormDifferences, po);
  });
  cv::Mat m(static_cast<int>(rows.size()), static_cast<int>(rows.empty() ? 0 : rows[0].size()), CV_32F);
  for (size_t i = 0; i < rows.size(); ++i)
    std::memcpy(m.ptr<float>(static_cast<int>(i)), rows[i].data(), rows[i].size() * sizeof(float));
  return m;
}

// [N, frames_in, C, H, W] float32 in [0,1] of every clip of the set.
torch::Tensor input_frames(const ClipSet& set, const PeerOptions& opt) {
  std::vector<torch::Tensor> clips(set.size());
  parallel_for(set.size(), 0, [&](size_t i) {
    const Clip clip = set.read(i);
    check_frames(clip, set, i, opt.frames_in);
    clips[i] = clip_to_tensor(clip, 0, opt.frames_in);
  });
  return torch::stack(clips);
}

// Standardised frame differences as Conv3d input: [N, C, frames_in − 1, H, W].
torch::Tensor difference_volume(const torch::Tensor& frames) {
  const torch::Tensor s = standardise_frames(frames);
  using torch::indexing::Slice;
  const torch::Tensor d = (s.index({Slice(), Slice(1)}) - s.index({Slice(), Slice(0, -1)})) * 4.0;
  return d.permute({0, 2, 1, 3, 4}).contiguous();
}

struct Cnn3dImpl : torch::nn::Module {
  Cnn3dImpl(int64_t channels, int64_t depth, int64_t classes) {
    namespace nn = torch::nn;
    features = register_module(
        "features",
        nn::Sequential(nn::Conv3d(nn::Conv3dOptions(channels, 32, 3).padding(1).bias(false)),
                       nn::BatchNorm3d(32), nn::ReLU(), nn::MaxPool3d(nn::MaxPool3dOptions({1, 2, 2})),
                       nn::Conv3d(nn::Conv3dOptions(32, 64, 3).padding(1).bias(false)), nn::BatchNorm3d(64),
                       nn::ReLU(), nn::MaxPool3d(nn::MaxPool3dOptions({depth >= 2 ? 2 : 1, 2, 2})),
                       nn::Conv3d(nn::Conv3dOptions(64, 128, 3).padding(1).bias(false)), nn::BatchNorm3d(128),
                       nn::ReLU(), nn::AdaptiveAvgPool3d(nn::AdaptiveAvgPool3dOptions({1, 4, 4}))));
    embed = register_module("embed", nn::Linear(128 * 16, 256));
    classify = register_module("classify", nn::Linear(256, classes));
  }
  torch::Tensor embedding(const torch::Tensor& x) {
    return torch::relu(embed->forward(features->forward(x).flatten(1)));
  }
  torch::nn::Sequential features{nullptr};
  torch::nn::Linear embed{nullptr}, classify{nullptr};
};
TORCH_MODULE(Cnn3d);

// Random shifts of up to ±2 px (zero fill), one per clip.
torch::Tensor random_shift(const torch::Tensor& x, SplitMix64& rng) {
  const int64_t H = x.size(3), W = x.size(4);
  torch::Tensor out = torch::zeros_like(x);
  using torch::indexing::Slice;
  for (int64_t b = 0; b < x.size(0); ++b) {
    const int64_t dy = rng.below(5) - 2, dx = rng.below(5) - 2;
    out.index_put_(
        {b, Slice(), Slice(), Slice(std::max<int64_t>(0, dy), H + std::min<int64_t>(0, dy)),
         Slice(std::max<int64_t>(0, dx), W + std::min<int64_t>(0, dx))},
        x.index({b, Slice(), Slice(), Slice(std::max<int64_t>(0, -dy), H - std::max<int64_t>(0, dy)),
                 Slice(std::max<int64_t>(0, -dx), W - std::max<int64_t>(0, dx))}));
  }
  return out;
}

cv::Mat embeddings(Cnn3d& net, const torch::Tensor& volumes) {
  torch::NoGradGuard ng;
  net->eval();
  std::vector<torch::Tensor> parts;
  for (int64_t a = 0; a < volumes.size(0); a += 64)
    parts.push_back(net->embedding(volumes.slice(0, a, std::min<int64_t>(a + 64, volumes.size(0)))));
  const torch::Tensor e = torch::cat(parts).contiguous();
  cv::Mat m(static_cast<int>(e.size(0)), static_cast<int>(e.size(1)), CV_32F);
  std::memcpy(m.data, e.data_ptr<float>(), e.numel() * sizeof(float));
  return m;
}

}  // namespace

Method lda_peer(const ClipSet& train, const ClipSet& eval, const PeerOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  const int classes = static_cast<int>(training_classes(train).size());
  const cv::Mat xt = norm_differences(train, opt), xe = norm_differences(eval, opt);
  const int dims = std::max(1, std::min({xt.rows - classes, xt.cols, opt.lda_pca_dims}));
  cv::PCA pca(xt, cv::noArray(), cv::PCA::DATA_AS_ROW, dims);
  cv::Mat labels(static_cast<int>(train.size()), 1, CV_32S);
  for (size_t i = 0; i < train.size(); ++i) labels.at<int>(static_cast<int>(i)) = train.label(i);
  const cv::Mat pt = pca.project(xt);
  cv::LDA lda(pt, labels, classes - 1);
  cv::Mat projected;
  lda.project(pca.project(xe)).convertTo(projected, CV_32F);
  auto desc = std::make_shared<cv::Mat>(projected);
  Method m;
  m.name = "peer: LDA, standardised frame differences " + std::to_string(opt.size) + "²";
  m.describe = [desc](const Fold&, int) { return *desc; };
  m.setup_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  m.note = "fitted on the training labels: PCA " + std::to_string(dims) + " → LDA " +
           std::to_string(classes - 1) + ", " + std::to_string(train.size()) + " training clips";
  return m;
}

PeerRun cnn3d_peer(const ClipSet& train, const ClipSet& eval, const PeerOptions& opt) {
  // Labels as dense indices (the set's labels may skip values).
  const std::vector<int> classes = training_classes(train);
  const int classes_n = static_cast<int>(classes.size());
  std::vector<int> label_of(static_cast<size_t>(classes.back()) + 1, -1);
  for (size_t k = 0; k < classes.size(); ++k) label_of[static_cast<size_t>(classes[k])] = static_cast<int>(k);
  torch::manual_seed(opt.seed);
  const torch::Tensor xt = difference_volume(input_frames(train, opt));
  const torch::Tensor xe = difference_volume(input_frames(eval, opt));
  torch::Tensor yt = torch::empty({static_cast<int64_t>(train.size())}, torch::kLong);
  for (size_t i = 0; i < train.size(); ++i)
    yt[static_cast<int64_t>(i)] = label_of[static_cast<size_t>(train.label(i))];

  Cnn3d net(xt.size(1), xt.size(2), classes_n);
  torch::optim::Adam adam(net->parameters(), torch::optim::AdamOptions(opt.lr));
  SplitMix64 rng(mix_seed(opt.seed, 0x3dc0ull));
  std::vector<int64_t> order(static_cast<size_t>(xt.size(0)));
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int64_t>(i);
  const int64_t batch = std::min<int64_t>(opt.batch, xt.size(0));
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed_min = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / 60.0;
  };
  const int64_t progress_total = opt.max_steps > 0 ? opt.max_steps : 0;
  std::unique_ptr<Progress> bar;
  if (opt.progress) bar = std::make_unique<Progress>("3-D CNN peer", progress_total, "steps");
  PeerRun run;
  size_t cursor = order.size();
  net->train();
  while (elapsed_min() < opt.minutes && (opt.max_steps <= 0 || run.steps < opt.max_steps)) {
    if (cursor + static_cast<size_t>(batch) > order.size()) {
      shuffle(order, rng);
      cursor = 0;
    }
    const torch::Tensor idx = torch::from_blob(order.data() + cursor, {batch}, torch::kLong).clone();
    cursor += static_cast<size_t>(batch);
    const torch::Tensor x = random_shift(xt.index_select(0, idx), rng);
    const torch::Tensor loss = torch::nn::functional::cross_entropy(net->classify->forward(net->embedding(x)),
                                                                    yt.index_select(0, idx));
    adam.zero_grad();
    loss.backward();
    adam.step();
    ++run.steps;
    if (bar) {
      char status[32];
      std::snprintf(status, sizeof status, "loss %.4f", loss.item<double>());
      bar->advance(1, status);
    }
  }
  run.minutes = elapsed_min();
  if (bar) bar->finish();
  {
    torch::NoGradGuard ng;
    net->eval();
    int64_t right = 0;
    for (int64_t a = 0; a < xt.size(0); a += 64) {
      const int64_t b = std::min<int64_t>(a + 64, xt.size(0));
      const torch::Tensor pred = net->classify->forward(net->embedding(xt.slice(0, a, b))).argmax(1);
      right += pred.eq(yt.slice(0, a, b)).sum().item<int64_t>();
    }
    run.train_accuracy = static_cast<double>(right) / static_cast<double>(xt.size(0));
  }
  auto desc = std::make_shared<cv::Mat>(embeddings(net, xe));
  run.method.name = "peer: 3-D CNN, standardised frame differences";
  run.method.describe = [desc](const Fold&, int) { return *desc; };
  char note[160];
  std::snprintf(note, sizeof note,
                "supervised on the training labels: %lld steps in %.1f min, training accuracy %.1f %%",
                static_cast<long long>(run.steps), run.minutes, 100 * run.train_accuracy);
  run.method.note = note;
  run.method.setup_seconds = run.minutes * 60;
  return run;
}

}  // namespace episodic::eval

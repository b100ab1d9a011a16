#include "train/recipe.h"

#include <condition_variable>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>

#include "model/fused_ops.h"
#include "model/model_info.h"
#include "util/error.h"

namespace episodic {
namespace {

void check_clips(const ModelOptions& mo, const torch::Tensor& clips) {
  EPISODIC_CHECK(
      clips.dim() == 5 && clips.size(1) >= mo.frames_in() + mo.frames_out(),
      "clips " << clips.sizes() << ", need [B, " << mo.frames_in() + mo.frames_out() << ", C, H, W]");
}

// The paper's recipe, and the base of the others: the input frames are the
// reconstruction targets, the frames after them the prediction targets.
class PaperRecipe : public Recipe {
 public:
  PaperRecipe(std::string name, double eta) : name_(std::move(name)), eta_(eta) {}
  std::string name() const override { return name_; }
  bool per_clip_loss() const override { return true; }
  RecipeOutput run(CompositeModel& model, const torch::Tensor& clips,
                   const torch::Tensor& /*labels*/ = torch::Tensor()) const override {
    const ModelOptions& mo = model->options();
    check_clips(mo, clips);
    RecipeOutput r;
    r.target_in = clips.narrow(1, 0, mo.frames_in());
    r.target_future = clips.narrow(1, mo.frames_in(), mo.frames_out());
    r.out = model->forward(r.target_in);
    r.loss = composite_loss(r.out, r.target_in, r.target_future, loss_options(clips, mo));
    return r;
  }

 protected:
  virtual LossOptions loss_options(const torch::Tensor& /*clips*/, const ModelOptions& /*mo*/) const {
    return LossOptions().eta(eta_);
  }
  std::string name_;
  double eta_;
};

// The two recipes beside "paper" (recipe.h says why each part is there):
// they differ only in where the supervised term's positives come from.
class MotionRecipe : public PaperRecipe {
 public:
  /// neighbours > 0: each clip's mutual top-k descriptor neighbours, paired
  /// by the trainer (Recipe::neighbour_positives); 0: the dataset's classes.
  MotionRecipe(std::string name, double eta, int64_t neighbours)
      : PaperRecipe(std::move(name), eta), neighbours_(neighbours) {}
  bool per_clip_loss() const override { return false; }  // the contrastive terms
  RecipeOutput run(CompositeModel& model, const torch::Tensor& clips,
                   const torch::Tensor& labels = torch::Tensor()) const override {
    EPISODIC_CHECK(labels.defined() && labels.dim() == 1 && labels.size(0) == clips.size(0),
                   "recipe '" << name() << "' needs a class label per clip, got "
                              << (labels.defined() ? labels.sizes() : torch::IntArrayRef{}) << " for "
                              << clips.size(0) << " clips");
    const ModelOptions& mo = model->options();
    check_clips(mo, clips);
    // Raw targets: the decoders start from the last frame (the encoder reads
    // the standardised frames, ModelOptions::input_norm).
    RecipeOutput r;
    r.target_in = clips.narrow(1, 0, mo.frames_in());
    r.target_future = clips.narrow(1, mo.frames_in(), mo.frames_out());
    r.out = model->forward(r.target_in);
    r.loss = composite_loss(r.out, r.target_in, r.target_future, loss_options(clips, mo));
    torch::Tensor view, reversed, shuffled;
    {
      torch::NoGradGuard ng;
      view = contrastive_view(r.target_in);
      reversed = view.flip(1);
      // The even frames, then the odd ones: neither the order nor its reverse (T >= 3).
      const int64_t t = view.size(1);
      std::vector<int64_t> perm;
      for (int64_t i = 0; i < t; i += 2) perm.push_back(i);
      for (int64_t i = 1; i < t; i += 2) perm.push_back(i);
      shuffled = view.index_select(1, torch::tensor(perm, torch::kLong).to(view.device()));
    }
    // One encoder pass for the three views.
    const int64_t b = view.size(0);
    torch::Tensor z = model->encode(torch::cat({view, reversed, shuffled}, 0));
    torch::Tensor nce = info_nce(r.out.latent, z.narrow(0, 0, b), {z.narrow(0, b, b), z.narrow(0, 2 * b, b)},
                                 kContrastTemperature);
    // The clips and their positive views, each with the clip's class (or pair).
    const torch::Tensor y = labels.to(r.out.latent.device(), torch::kLong);
    r.loss.total = r.loss.total + kContrastWeight * nce +
                   kLabelContrastWeight *
                       supervised_contrast(torch::cat({r.out.latent, z.narrow(0, 0, b)}, 0),
                                           torch::cat({y, y}, 0), kContrastTemperature);
    return r;
  }
  void adapt(ModelOptions& o) const override {
    o.decoder_input_norm("batch");
    o.input_norm("frame");
    o.encoder_input("diff");
    o.decoder_context("last-frame").context_channels(kContextChannels);
  }
  bool needs_labels() const override { return neighbours_ == 0; }
  int64_t neighbour_positives() const override { return neighbours_; }

 protected:
  LossOptions loss_options(const torch::Tensor& clips, const ModelOptions& mo) const override {
    return PaperRecipe::loss_options(clips, mo).diff_weight(kMotionDiffWeight);
  }

 private:
  int64_t neighbours_;
};

}  // namespace

torch::Tensor contrastive_view(const torch::Tensor& frames) {
  EPISODIC_CHECK(frames.dim() == 5, "frames must be [B, T, C, H, W], got " << frames.sizes());
  namespace F = torch::nn::functional;
  const int64_t b = frames.size(0), t = frames.size(1), c = frames.size(2), h = frames.size(3),
                w = frames.size(4);
  const auto opt = frames.options();
  // Background erasing: a random frame of the same clip in every frame.
  torch::Tensor k = torch::randint(0, t, {b}, opt.dtype(torch::kLong));
  torch::Tensor still = frames.index({torch::arange(b, opt.dtype(torch::kLong)), k}).unsqueeze(1);
  torch::Tensor lam = torch::rand({b, 1, 1, 1, 1}, opt) * 0.3;
  torch::Tensor x = (1 - lam) * frames + lam * still;
  // Colour and exposure jitter.
  x = x * (0.75 + 0.5 * torch::rand({b, 1, c, 1, 1}, opt)) + (torch::rand({b, 1, c, 1, 1}, opt) - 0.5) * 0.2;
  x = x * (1 + (torch::rand({b, 1, 1, 1, 1}, opt) - 0.5) * 0.3 *
                   torch::linspace(-1, 1, t, opt).view({1, t, 1, 1, 1}));
  // Zoom and shift per clip, shake per frame (affine grid in [-1, 1] units).
  torch::Tensor zoom = 0.85 + 0.15 * torch::rand({b, 1}, opt);
  torch::Tensor shift = (torch::rand({b, 1, 2}, opt) - 0.5) * 0.24 +
                        (torch::rand({b, t, 2}, opt) - 0.5) * 0.06;
  torch::Tensor theta = torch::zeros({b, t, 2, 3}, opt);
  theta.select(3, 0).select(2, 0).copy_(zoom.expand({b, t}));
  theta.select(3, 1).select(2, 1).copy_(zoom.expand({b, t}));
  theta.select(3, 2).copy_(shift);
  torch::Tensor flat = x.reshape({b * t, c, h, w});
  torch::Tensor grid = F::affine_grid(theta.reshape({b * t, 2, 3}), {b * t, c, h, w},
                                      /*align_corners=*/false);
  flat = F::grid_sample(
      flat, grid,
      F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kBorder).align_corners(false));
  x = flat.reshape({b, t, c, h, w});
  return (x + 0.02 * torch::randn_like(x)).clamp(0, 1);
}

torch::Tensor info_nce(const torch::Tensor& anchor, const torch::Tensor& positive,
                       const std::vector<torch::Tensor>& hard_negatives, double temperature) {
  EPISODIC_CHECK(
      anchor.dim() == 2 && anchor.sizes() == positive.sizes(),
      "InfoNCE needs anchors and positives [B, D], got " << anchor.sizes() << " and " << positive.sizes());
  namespace F = torch::nn::functional;
  const auto unit = [](const torch::Tensor& v) { return F::normalize(v, F::NormalizeFuncOptions().dim(1)); };
  const torch::Tensor a = unit(anchor);
  std::vector<torch::Tensor> logits = {
      a.matmul(unit(positive).t())};  // [B, B]: row i's positive on the diagonal
  for (const auto& n : hard_negatives) {
    EPISODIC_CHECK(n.sizes() == anchor.sizes(),
                   "hard negatives must be [B, D] like the anchors, got " << n.sizes());
    logits.push_back((a * unit(n)).sum(1, true));  // [B, 1]
  }
  const torch::Tensor l = torch::cat(logits, 1) / temperature;
  return F::cross_entropy(l, torch::arange(anchor.size(0), anchor.options().dtype(torch::kLong)));
}

torch::Tensor supervised_contrast(const torch::Tensor& latents, const torch::Tensor& labels,
                                  double temperature) {
  EPISODIC_CHECK(latents.dim() == 2 && labels.dim() == 1 && labels.size(0) == latents.size(0),
                 "supervised contrast needs latents [N, D] and labels [N], got " << latents.sizes() << " and "
                                                                                 << labels.sizes());
  namespace F = torch::nn::functional;
  const int64_t n = latents.size(0);
  const torch::Tensor z = F::normalize(latents, F::NormalizeFuncOptions().dim(1));
  const torch::Tensor self = torch::eye(n, latents.options().dtype(torch::kBool));
  // Row i's log-softmax over every other row.
  const torch::Tensor logits = (z.matmul(z.t()) / temperature).masked_fill(self, -1e9);
  const torch::Tensor log_p = logits - logits.logsumexp(1, /*keepdim=*/true);
  const torch::Tensor y = labels.to(torch::kLong);
  const torch::Tensor pos =
      y.unsqueeze(1).eq(y.unsqueeze(0)).logical_and(self.logical_not()).logical_and(y.ge(0).unsqueeze(1));
  const torch::Tensor count = pos.sum(1);  // positives per row
  const torch::Tensor anchors = count.gt(0);
  if (!anchors.any().item<bool>()) return latents.sum() * 0;
  const torch::Tensor per_row = -(log_p * pos.to(log_p.dtype())).sum(1) /
                                count.clamp_min(1).to(log_p.dtype());
  return per_row.masked_select(anchors).mean();
}

namespace {

// The registered recipes beside "paper", with the source of their positives.
const std::vector<std::pair<std::string, int64_t>>& motion_recipes() {
  static const std::vector<std::pair<std::string, int64_t>> r = {
      {"motion-neighbours", kNeighbourPositives},  // mutual descriptor neighbours: no labels
      {"motion-label", 0}};                        // every clip of the same class
  return r;
}

// Recipes that were registered once, with what replaces them; their last
// figures are in docs/recipes.md ("Appendix: retired recipes").
const char* retired_recipe_replacement(const std::string& name) {
  static const char* const label_free[] = {
      "fast",           "fast-2speed",   "motion-loss",        "diff-input",      "motion",
      "motion-targets", "motion-colour", "motion-colour-norm", "motion-contrast", "motion-swap",
      "motion-diff",    "motion-content"};
  for (const char* n : label_free)
    if (name == n) return "motion-neighbours";
  return nullptr;
}

}  // namespace

std::vector<std::string> recipe_names() {
  std::vector<std::string> names = {"paper"};
  for (const auto& r : motion_recipes()) names.push_back(r.first);
  return names;
}

namespace {

// Threads kept for run_in_parts: made on first use, never ended (a training
// run uses them every step). Thread i runs the task given to it and waits.
class PartThreads {
 public:
  static PartThreads& get() {
    static PartThreads* pool = new PartThreads;  // outlives every static user
    return *pool;
  }
  /// Runs tasks[i] on thread i (made on demand) and `here` on the calling
  /// thread meanwhile; returns when all are done. One call at a time: a
  /// second caller waits for the first's to end.
  void run(const std::vector<std::function<void()>>& tasks, const std::function<void()>& here) {
    std::lock_guard<std::mutex> one_at_a_time(run_mu_);
    {
      std::lock_guard<std::mutex> lock(mu_);
      while (workers_.size() < tasks.size()) {
        workers_.push_back(std::make_unique<Slot>());
        Slot* slot = workers_.back().get();
        std::thread([this, slot] { loop(*slot); }).detach();
      }
      for (size_t i = 0; i < tasks.size(); ++i) {
        workers_[i]->task = &tasks[i];
        ++workers_[i]->generation;
      }
      pending_ = tasks.size();
    }
    wake_.notify_all();
    here();
    std::unique_lock<std::mutex> lock(mu_);
    done_.wait(lock, [&] { return pending_ == 0; });
  }

 private:
  struct Slot {
    const std::function<void()>* task = nullptr;
    uint64_t generation = 0;
  };
  void loop(Slot& slot) {
    uint64_t seen = 0;
    std::unique_lock<std::mutex> lock(mu_);
    for (;;) {
      wake_.wait(lock, [&] { return slot.generation != seen; });
      seen = slot.generation;
      const std::function<void()>* task = slot.task;
      lock.unlock();
      (*task)();  // catches its own errors (run_in_parts)
      lock.lock();
      if (--pending_ == 0) done_.notify_all();
    }
  }
  std::mutex run_mu_, mu_;
  std::condition_variable wake_, done_;
  std::vector<std::unique_ptr<Slot>> workers_;
  size_t pending_ = 0;
};

}  // namespace

int64_t batch_parts(const Recipe& recipe, const CompositeModel& model, int64_t batch, int threads) {
  const int64_t parts = std::min<int64_t>(threads, batch);
  if (parts < 2 || !recipe.per_clip_loss() || model->options().decoder_input_norm() == "batch") return 1;
  for (const auto& p : model->parameters())
    if (!p.is_cpu()) return 1;
  const double part_gflop = describe_model(model->options()).flops_train_per_clip / 1e9 *
                            static_cast<double>((batch + parts - 1) / parts);
  return part_gflop <= kMaxPartTrainGflop ? parts : 1;
}

RecipeOutput run_in_parts(const Recipe& recipe, CompositeModel& model, const torch::Tensor& clips,
                          const torch::Tensor& labels, int64_t parts) {
  const int64_t b = clips.size(0);
  EPISODIC_CHECK(parts >= 1 && parts <= b, "batch of " << b << " clips in " << parts << " parts");
  if (parts == 1) {
    RecipeOutput r = recipe.run(model, clips, labels);
    r.loss.total.backward();
    return r;
  }
  std::vector<torch::Tensor> params;
  for (const auto& p : model->parameters())
    if (p.requires_grad()) params.push_back(p);
  // Each part's seed from this thread's generator, in part order.
  std::vector<uint64_t> seeds(static_cast<size_t>(parts));
  {
    at::Generator gen = model_generator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    for (auto& s : seeds) s = gen.get<at::CPUGeneratorImpl>()->random64();
  }
  struct Part {
    LossParts loss;
    std::vector<torch::Tensor> grads;
    std::exception_ptr error;
  };
  std::vector<Part> out(static_cast<size_t>(parts));
  auto run_part = [&](int64_t i) {
    Part& part = out[static_cast<size_t>(i)];
    try {
      const int64_t from = b * i / parts, n = b * (i + 1) / parts - from;
      ScopedIntraOpThreads one(1);
      ScopedThreadGenerator gen(seeds[static_cast<size_t>(i)]);
      RecipeOutput r = recipe.run(model, clips.narrow(0, from, n),
                                  labels.defined() ? labels.narrow(0, from, n) : torch::Tensor());
      const double w = static_cast<double>(n) / static_cast<double>(b);
      part.grads = torch::autograd::grad({r.loss.total * w}, params, /*grad_outputs=*/{},
                                         /*retain_graph=*/false, /*create_graph=*/false,
                                         /*allow_unused=*/true);
      auto scaled = [&](const torch::Tensor& t) { return t.defined() ? (t.detach() * w) : t; };
      part.loss = {scaled(r.loss.total), scaled(r.loss.recon), scaled(r.loss.pred), scaled(r.loss.recon_diff),
                   scaled(r.loss.pred_diff)};
    } catch (...) {
      part.error = std::current_exception();
    }
  };
  std::vector<std::function<void()>> others;
  for (int64_t i = 1; i < parts; ++i) others.emplace_back([&run_part, i] { run_part(i); });
  PartThreads::get().run(others, [&] { run_part(0); });
  for (const Part& p : out)
    if (p.error) std::rethrow_exception(p.error);
  // The gradients, added in part order.
  for (size_t k = 0; k < params.size(); ++k) {
    torch::Tensor g;
    for (const Part& p : out)
      if (p.grads[k].defined()) g = g.defined() ? g + p.grads[k] : p.grads[k];
    if (!g.defined()) continue;
    torch::Tensor& grad = params[k].mutable_grad();
    grad = grad.defined() ? grad + g : g;
  }
  RecipeOutput r;
  auto sum = [&](torch::Tensor LossParts::*field) {
    torch::Tensor t;
    for (const Part& p : out)
      if ((p.loss.*field).defined()) t = t.defined() ? t + p.loss.*field : p.loss.*field;
    return t;
  };
  r.loss = {sum(&LossParts::total), sum(&LossParts::recon), sum(&LossParts::pred),
            sum(&LossParts::recon_diff), sum(&LossParts::pred_diff)};
  return r;
}

std::unique_ptr<Recipe> make_recipe(const std::string& name, const OptimOptions& optim) {
  if (name == "paper") return std::make_unique<PaperRecipe>(name, optim.eta);
  for (const auto& r : motion_recipes())
    if (r.first == name) return std::make_unique<MotionRecipe>(name, optim.eta, r.second);
  if (const char* instead = retired_recipe_replacement(name))
    throw Error("recipe '" + name + "' was retired (its last figures: docs/recipes.md, appendix); use '" +
                instead + "' (no labels) or 'motion-label' (with class labels)");
  std::string known;
  for (const auto& n : recipe_names()) known += (known.empty() ? "" : ", ") + n;
  throw Error("recipe '" + name + "' is unknown (known: " + known + ")");
}

}  // namespace episodic

#include "train/recipe.h"

#include <condition_variable>
#include <exception>
#include <functional>
#include <mutex>
#include <optional>
#include <thread>

#include <unistd.h>

#include "model/fused_ops.h"
#include "model/model_info.h"
#include "util/error.h"

namespace episodic {
namespace {

// Threads kept for run_in_parts: made on first use, never ended (a training
// run uses them every step). Thread i runs the task given to it and waits.
class PartThreads {
 public:
  /// This process's threads. A child made by fork() has none of its
  /// parent's threads: it gets a pool of its own.
  static PartThreads& get() {
    static std::mutex mu;
    static PartThreads* pool = nullptr;  // never deleted: outlives every static user
    static pid_t owner = 0;
    std::lock_guard<std::mutex> lock(mu);
    if (!pool || owner != ::getpid()) {
      pool = new PartThreads;
      owner = ::getpid();
    }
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

// Seeds for n parts' generators, drawn from this thread's, in part order.
std::vector<uint64_t> part_seeds(int64_t n) {
  std::vector<uint64_t> seeds(static_cast<size_t>(n));
  at::Generator gen = model_generator();
  std::lock_guard<std::mutex> lock(gen.mutex());
  for (auto& s : seeds) s = gen.get<at::CPUGeneratorImpl>()->random64();
  return seeds;
}

// A batch of b clips in `count` consecutive parts.
struct Parts {
  int64_t b, count;
  Parts(int64_t clips, int64_t parts) : b(clips), count(parts) {}
  int64_t from(int64_t i) const { return b * i / count; }
  int64_t size(int64_t i) const { return b * (i + 1) / count - from(i); }
  double share(int64_t i) const { return static_cast<double>(size(i)) / static_cast<double>(b); }
  /// Part i of a tensor over the batch (dimension 0); undefined stays so.
  torch::Tensor of(const torch::Tensor& t, int64_t i) const {
    return t.defined() ? t.narrow(0, from(i), size(i)) : t;
  }
  /// work(i) for every part, each on its own thread (part 0 on this one)
  /// with one intra-op thread and, given seeds, a generator seeded with
  /// seeds[i]. The first part's error (in part order) is rethrown here.
  void run(const std::vector<uint64_t>& seeds, const std::function<void(int64_t)>& work) const {
    std::vector<std::exception_ptr> errors(static_cast<size_t>(count));
    auto one = [&](int64_t i) {
      try {
        ScopedIntraOpThreads single(1);
        std::optional<ScopedThreadGenerator> gen;
        if (!seeds.empty()) gen.emplace(seeds[static_cast<size_t>(i)]);
        work(i);
      } catch (...) {
        errors[static_cast<size_t>(i)] = std::current_exception();
      }
    };
    std::vector<std::function<void()>> others;
    for (int64_t i = 1; i < count; ++i) others.emplace_back([&one, i] { one(i); });
    PartThreads::get().run(others, [&] { one(0); });
    for (const auto& e : errors)
      if (e) std::rethrow_exception(e);
  }
};

std::vector<torch::Tensor> trained_parameters(CompositeModel& model) {
  std::vector<torch::Tensor> params;
  for (const auto& p : model->parameters())
    if (p.requires_grad()) params.push_back(p);
  return params;
}

// d outputs / d inputs with outputs' gradients `seed` (empty: ones); an input
// the outputs do not reach gets an undefined gradient.
std::vector<torch::Tensor> gradients(const std::vector<torch::Tensor>& outputs,
                                     const std::vector<torch::Tensor>& inputs,
                                     const std::vector<torch::Tensor>& seed) {
  return torch::autograd::grad(outputs, inputs, seed, /*retain_graph=*/false, /*create_graph=*/false,
                               /*allow_unused=*/true);
}

// Adds every part's gradients into the parameters' grads, in part order.
void add_gradients(const std::vector<torch::Tensor>& params,
                   const std::vector<std::vector<torch::Tensor>>& parts) {
  for (size_t k = 0; k < params.size(); ++k) {
    torch::Tensor g;
    for (const auto& part : parts)
      if (k < part.size() && part[k].defined()) g = g.defined() ? g + part[k] : part[k];
    if (!g.defined()) continue;
    torch::Tensor grad = params[k].mutable_grad();
    params[k].mutable_grad() = grad.defined() ? grad + g : g;
  }
}

LossParts scaled(const LossParts& l, double w) {
  auto x = [w](const torch::Tensor& t) { return t.defined() ? t.detach() * w : t; };
  return {x(l.total), x(l.recon), x(l.pred), x(l.recon_diff), x(l.pred_diff)};
}

LossParts sum_of(const std::vector<LossParts>& parts) {
  auto sum = [&](torch::Tensor LossParts::*field) {
    torch::Tensor t;
    for (const LossParts& p : parts)
      if ((p.*field).defined()) t = t.defined() ? t + p.*field : p.*field;
    return t;
  };
  return {sum(&LossParts::total), sum(&LossParts::recon), sum(&LossParts::pred), sum(&LossParts::recon_diff),
          sum(&LossParts::pred_diff)};
}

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
  bool runs_in_parts(const CompositeModel& model) const override {
    return model->options().decoder_input_norm() != "batch";
  }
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
  bool runs_in_parts(const CompositeModel& /*model*/) const override { return true; }
  RecipeOutput run(CompositeModel& model, const torch::Tensor& clips,
                   const torch::Tensor& labels = torch::Tensor()) const override {
    check_inputs(model, clips, labels);
    const ModelOptions& mo = model->options();
    // Raw targets: the decoders start from the last frame (the encoder reads
    // the standardised frames, ModelOptions::input_norm).
    RecipeOutput r;
    r.target_in = clips.narrow(1, 0, mo.frames_in());
    r.target_future = clips.narrow(1, mo.frames_in(), mo.frames_out());
    r.out = model->forward(r.target_in);
    r.loss = composite_loss(r.out, r.target_in, r.target_future, loss_options(clips, mo));
    // One encoder pass for the three views.
    const torch::Tensor views = views_of(r.target_in);
    const int64_t b = clips.size(0);
    const torch::Tensor z = model->encode(views);
    r.loss.total = r.loss.total + coupled_terms(r.out.latent, z.narrow(0, 0, b), z.narrow(0, b, b),
                                                z.narrow(0, 2 * b, b), labels);
    return r;
  }
  // The staged step recipe.h describes; each stage's comment says where it runs.
  RecipeOutput parted_step(CompositeModel& model, const torch::Tensor& clips, const torch::Tensor& labels,
                           int64_t parts) const override {
    const int64_t b = clips.size(0);
    check_inputs(model, clips, labels);
    const ModelOptions& mo = model->options();
    const Parts split(b, parts);
    const std::vector<torch::Tensor> params = trained_parameters(model);
    const torch::Tensor target_in = clips.narrow(1, 0, mo.frames_in());
    const torch::Tensor target_future = clips.narrow(1, mo.frames_in(), mo.frames_out());
    // Here: the views of the whole batch, drawn as run() draws them.
    const torch::Tensor views = views_of(target_in);
    struct Part {
      torch::Tensor latent, z;            // from the encoder, with its graph
      torch::Tensor latent_leaf, z_leaf;  // the same values, where the coupled terms start
      torch::Tensor v_grad;               // d loss / d the part's decoder input
      std::vector<torch::Tensor> decoder_grads, encoder_grads;
      LossParts loss;
    };
    std::vector<Part> part(static_cast<size_t>(parts));
    auto view_rows = [&](int64_t i) {  // part i's rows of the three views, [3 n, ...]
      std::vector<torch::Tensor> rows;
      for (int64_t k = 0; k < 3; ++k) rows.push_back(views.narrow(0, k * b + split.from(i), split.size(i)));
      return torch::cat(rows, 0);
    };
    // Parts: encode the clips and their views.
    const std::vector<uint64_t> seeds = part_seeds(2 * parts);
    split.run({seeds.begin(), seeds.begin() + parts}, [&](int64_t i) {
      Part& p = part[static_cast<size_t>(i)];
      p.latent = model->encode(split.of(target_in, i));
      p.z = model->encode(view_rows(i));
    });
    // Here: the terms that compare the clips, and V standardised over the batch.
    std::vector<torch::Tensor> latents, zs[3], leaves;
    for (int64_t i = 0; i < parts; ++i) {
      Part& p = part[static_cast<size_t>(i)];
      const int64_t n = split.size(i);
      p.latent_leaf = p.latent.detach().requires_grad_(true);
      p.z_leaf = p.z.detach().requires_grad_(true);
      latents.push_back(p.latent_leaf);
      for (int64_t k = 0; k < 3; ++k) zs[k].push_back(p.z_leaf.narrow(0, k * n, n));
      leaves.push_back(p.latent_leaf);
      leaves.push_back(p.z_leaf);
    }
    const torch::Tensor latent = torch::cat(latents, 0);
    const torch::Tensor coupled = coupled_terms(latent, torch::cat(zs[0], 0), torch::cat(zs[1], 0),
                                                torch::cat(zs[2], 0), labels);
    const torch::Tensor v = model->decoder_input(latent);
    // Parts: decode and score their clips.
    split.run({seeds.begin() + parts, seeds.end()}, [&](int64_t i) {
      Part& p = part[static_cast<size_t>(i)];
      const torch::Tensor vi = split.of(v, i).detach().requires_grad_(true);
      const torch::Tensor in = split.of(target_in, i);
      const ModelOutput out = model->decode(model->with_latent_noise(vi), model->context_frame(in));
      const LossParts loss = composite_loss(out, in, split.of(target_future, i),
                                            loss_options(split.of(clips, i), mo));
      std::vector<torch::Tensor> inputs = params;
      inputs.push_back(vi);
      std::vector<torch::Tensor> g = gradients({loss.total * split.share(i)}, inputs, {});
      p.v_grad = g.back();
      g.pop_back();
      p.decoder_grads = std::move(g);
      p.loss = scaled(loss, split.share(i));
    });
    // Here: the coupled terms and V's standardisation back to the latents.
    std::vector<torch::Tensor> v_grads;
    for (const Part& p : part) v_grads.push_back(p.v_grad);
    const std::vector<torch::Tensor> leaf_grads = gradients(
        {coupled, v}, leaves, {torch::ones_like(coupled), torch::cat(v_grads, 0)});
    // Parts: through their encoders (none to train when it is frozen).
    if (part.front().latent.requires_grad())
      split.run({}, [&](int64_t i) {
        Part& p = part[static_cast<size_t>(i)];
        const torch::Tensor& gl = leaf_grads[static_cast<size_t>(2 * i)];
        const torch::Tensor& gz = leaf_grads[static_cast<size_t>(2 * i + 1)];
        p.encoder_grads = gradients(
            {p.latent, p.z}, params,
            {gl.defined() ? gl : torch::zeros_like(p.latent), gz.defined() ? gz : torch::zeros_like(p.z)});
      });
    std::vector<std::vector<torch::Tensor>> grads;
    for (const Part& p : part) grads.push_back(p.decoder_grads);
    for (const Part& p : part) grads.push_back(p.encoder_grads);
    add_gradients(params, grads);
    std::vector<LossParts> losses;
    for (const Part& p : part) losses.push_back(p.loss);
    RecipeOutput r;
    r.loss = sum_of(losses);
    r.loss.total = r.loss.total + coupled.detach();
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
  void check_inputs(CompositeModel& model, const torch::Tensor& clips, const torch::Tensor& labels) const {
    EPISODIC_CHECK(labels.defined() && labels.dim() == 1 && labels.size(0) == clips.size(0),
                   "recipe '" << name() << "' needs a class label per clip, got "
                              << (labels.defined() ? labels.sizes() : torch::IntArrayRef{}) << " for "
                              << clips.size(0) << " clips");
    check_clips(model->options(), clips);
  }
  // The positive view of every clip, then the view played backwards, then
  // its frames shuffled: [3 B, T, C, H, W], no gradient.
  static torch::Tensor views_of(const torch::Tensor& target_in) {
    torch::NoGradGuard ng;
    const torch::Tensor view = contrastive_view(target_in);
    // The even frames, then the odd ones: neither the order nor its reverse (T >= 3).
    const int64_t t = view.size(1);
    std::vector<int64_t> perm;
    for (int64_t i = 0; i < t; i += 2) perm.push_back(i);
    for (int64_t i = 1; i < t; i += 2) perm.push_back(i);
    const torch::Tensor shuffled = view.index_select(1, torch::tensor(perm, torch::kLong).to(view.device()));
    return torch::cat({view, view.flip(1), shuffled}, 0);
  }
  // The terms that compare the clips of a batch: InfoNCE of the latents
  // against their views' (the reversed and shuffled views as hard
  // negatives), and the supervised term over the clips and their positive
  // views, each with the clip's class (or pair).
  static torch::Tensor coupled_terms(const torch::Tensor& latent, const torch::Tensor& z_view,
                                     const torch::Tensor& z_reversed, const torch::Tensor& z_shuffled,
                                     const torch::Tensor& labels) {
    const torch::Tensor nce = info_nce(latent, z_view, {z_reversed, z_shuffled}, kContrastTemperature);
    const torch::Tensor y = labels.to(latent.device(), torch::kLong);
    return kContrastWeight * nce + kLabelContrastWeight * supervised_contrast(torch::cat({latent, z_view}, 0),
                                                                              torch::cat({y, y}, 0),
                                                                              kContrastTemperature);
  }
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

bool Recipe::runs_in_parts(const CompositeModel& /*model*/) const { return false; }

RecipeOutput Recipe::run_in_parts(CompositeModel& model, const torch::Tensor& clips,
                                  const torch::Tensor& labels, int64_t parts) const {
  const int64_t b = clips.size(0);
  EPISODIC_CHECK(parts >= 1 && parts <= b, "batch of " << b << " clips in " << parts << " parts");
  if (parts == 1) {
    RecipeOutput r = run(model, clips, labels);
    r.loss.total.backward();
    return r;
  }
  EPISODIC_CHECK(runs_in_parts(model), "recipe '" << name() << "' cannot run its batch in parts");
  return parted_step(model, clips, labels, parts);
}

RecipeOutput Recipe::parted_step(CompositeModel& model, const torch::Tensor& clips,
                                 const torch::Tensor& labels, int64_t parts) const {
  // A loss that is the mean of each clip's: each part's, weighted by its share.
  const Parts split(clips.size(0), parts);
  const std::vector<torch::Tensor> params = trained_parameters(model);
  std::vector<LossParts> losses(static_cast<size_t>(parts));
  std::vector<std::vector<torch::Tensor>> grads(static_cast<size_t>(parts));
  split.run(part_seeds(parts), [&](int64_t i) {
    RecipeOutput r = run(model, split.of(clips, i), split.of(labels, i));
    const double w = split.share(i);
    grads[static_cast<size_t>(i)] = gradients({r.loss.total * w}, params, {});
    losses[static_cast<size_t>(i)] = scaled(r.loss, w);
  });
  add_gradients(params, grads);
  RecipeOutput r;
  r.loss = sum_of(losses);
  return r;
}

int64_t batch_parts(const Recipe& recipe, const CompositeModel& model, int64_t batch, int threads) {
  const int64_t parts = std::min<int64_t>(threads, batch);
  if (parts < 2 || !recipe.runs_in_parts(model)) return 1;
  for (const auto& p : model->parameters())
    if (!p.is_cpu()) return 1;
  const double part_gflop = describe_model(model->options()).flops_train_per_clip / 1e9 *
                            static_cast<double>((batch + parts - 1) / parts);
  return part_gflop <= kMaxPartTrainGflop ? parts : 1;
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

#include "train/recipe.h"

#include "util/error.h"

namespace episodic {
namespace {

void check_clips(const ModelOptions& mo, const torch::Tensor& clips) {
  EPISODIC_CHECK(clips.dim() == 5 && clips.size(1) >= mo.frames_in() + mo.frames_out(),
                 "clips " << clips.sizes() << ", need [B, " << mo.frames_in() + mo.frames_out()
                          << ", C, H, W]");
}

// The paper's recipe, and the base of the others: the input frames are the
// reconstruction targets, the frames after them the prediction targets.
class PaperRecipe : public Recipe {
 public:
  PaperRecipe(std::string name, double eta) : name_(std::move(name)), eta_(eta) {}
  std::string name() const override { return name_; }
  RecipeOutput run(CompositeModel& model, const torch::Tensor& clips) const override {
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

// The short-budget recipes: the paper's network and targets, the latent
// standardised before the decoders, optionally a two-speed optimiser, the
// motion-weighted loss and the frame-difference encoder input.
struct FastSpec {
  bool weighted = false, diff_input = false;
  EncoderSchedule schedule;
  bool diff_output = false;  ///< decoders also emit differences (motion-targets)
  bool coarse = false;       ///< the coarse colour path (motion-colour)
};

class FastRecipe : public PaperRecipe {
 public:
  FastRecipe(std::string name, double eta, FastSpec spec) : PaperRecipe(std::move(name), eta), spec_(spec) {}
  void adapt(ModelOptions& o) const override {
    o.decoder_input_norm("batch");
    if (spec_.diff_input) o.encoder_input("frames+diff");
    if (spec_.diff_output) o.decoder_output("frames+diff").diff_scale(kMotionDiffScale);
    if (spec_.coarse) o.coarse_grid(kColourGrid).colour_units(kColourUnits).colour_weight(kColourWeight);
  }
  EncoderSchedule encoder_schedule() const override { return spec_.schedule; }

 protected:
  LossOptions loss_options(const torch::Tensor& clips, const ModelOptions& mo) const override {
    LossOptions lo = PaperRecipe::loss_options(clips, mo).diff_weight(kMotionDiffWeight);
    if (!spec_.weighted) return lo;
    torch::NoGradGuard ng;
    torch::Tensor w = motion_weights(clips.narrow(1, 0, mo.frames_in() + mo.frames_out()));
    return lo.weight_recon(w.narrow(1, 0, mo.frames_in()))
        .weight_pred(w.narrow(1, mo.frames_in(), mo.frames_out()));
  }

 private:
  FastSpec spec_;
};

}  // namespace

torch::Tensor motion_weights(const torch::Tensor& clips, double lambda) {
  EPISODIC_CHECK(clips.dim() == 5 && clips.size(1) >= 2,
                 "motion weights need clips [B, T >= 2, C, H, W], got " << clips.sizes());
  const int64_t b = clips.size(0), t = clips.size(1), h = clips.size(3), w = clips.size(4);
  torch::Tensor d = (clips.narrow(1, 1, t - 1) - clips.narrow(1, 0, t - 1)).abs().amax(2);  // [B,T-1,H,W]
  // Frame t is weighted by the change into it (t ≥ 1) and out of it (t ≤ T-2),
  // so both the place an object leaves and the place it arrives count.
  torch::Tensor into = torch::cat({d.narrow(1, 0, 1), d}, 1);
  torch::Tensor out_of = torch::cat({d, d.narrow(1, t - 2, 1)}, 1);
  torch::Tensor m = torch::maximum(into, out_of).reshape({b * t, 1, h, w});
  m = torch::max_pool2d(m, 3, 1, 1).reshape({b, t, 1, h, w});
  return 1.0 + lambda * m;
}

// Every recipe but "paper", by name, in the order recipe_names() lists them.
static const std::vector<std::pair<std::string, FastSpec>>& fast_recipes() {
  static const std::vector<std::pair<std::string, FastSpec>> r = {
      {"fast", {}},
      {"fast-2speed", {false, false, {kFastEncoderWarmupSteps, kFastEncoderLrScale}}},
      {"motion-loss", {true, false, {}}},
      {"diff-input", {false, true, {}}},
      {"motion", {true, true, {}}},
      {"motion-targets", {false, true, {}, true}},
      {"motion-colour", {false, true, {}, true, true}}};
  return r;
}

std::vector<std::string> recipe_names() {
  std::vector<std::string> names = {"paper"};
  for (const auto& r : fast_recipes()) names.push_back(r.first);
  return names;
}

std::unique_ptr<Recipe> make_recipe(const std::string& name, const OptimOptions& optim) {
  if (name == "paper") return std::make_unique<PaperRecipe>(name, optim.eta);
  for (const auto& r : fast_recipes())
    if (r.first == name) return std::make_unique<FastRecipe>(name, optim.eta, r.second);
  std::string known;
  for (const auto& n : recipe_names()) known += (known.empty() ? "" : ", ") + n;
  throw Error("recipe '" + name + "' is unknown (known: " + known + ")");
}

}  // namespace episodic

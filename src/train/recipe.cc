#include "train/recipe.h"

#include "util/error.h"

namespace episodic {
namespace {

class PaperRecipe : public Recipe {
 public:
  explicit PaperRecipe(double eta) : eta_(eta) {}
  std::string name() const override { return "paper"; }
  RecipeOutput run(CompositeModel& model, const torch::Tensor& clips) const override {
    const ModelOptions& mo = model->options();
    EPISODIC_CHECK(clips.dim() == 5 && clips.size(1) >= mo.frames_in() + mo.frames_out(),
                   "clips " << clips.sizes() << ", need [B, " << mo.frames_in() + mo.frames_out()
                            << ", C, H, W]");
    RecipeOutput r;
    r.target_in = clips.narrow(1, 0, mo.frames_in());
    r.target_future = clips.narrow(1, mo.frames_in(), mo.frames_out());
    r.out = model->forward(r.target_in);
    r.loss = composite_loss(r.out, r.target_in, r.target_future, LossOptions().eta(eta_));
    return r;
  }

 private:
  double eta_;
};

}  // namespace

std::vector<std::string> recipe_names() { return {"paper"}; }

std::unique_ptr<Recipe> make_recipe(const std::string& name, const OptimOptions& optim) {
  if (name == "paper") return std::make_unique<PaperRecipe>(optim.eta);
  std::string known;
  for (const auto& n : recipe_names()) known += (known.empty() ? "" : ", ") + n;
  throw Error("recipe '" + name + "' is unknown (known: " + known + ")");
}

}  // namespace episodic

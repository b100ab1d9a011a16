// episodic/train/recipe.h — training recipes: how a batch of clips becomes the
// model's input, its targets and the loss.
//
// Usage:
//   auto recipe = episodic::make_recipe("paper", opt.optim);
//   episodic::RecipeOutput r = recipe->run(model, clips);   // clips [B, T, C, H, W]
//   r.loss.total.backward();
//
// A recipe is chosen by name (`--recipe`, default "paper") and recorded in
// every checkpoint; a run resumes only with the recipe it was started with.
// New recipes (a motion-weighted loss, frame-difference input, …) are added
// as further Recipe subclasses registered in make_recipe() — the trainer,
// the loader and the checkpoint format stay as they are.
//
// "paper": input = frames [0, frames_in), targets = the same frames for the
// reconstruction decoder and frames [frames_in, frames_in + frames_out) for
// the prediction decoder; loss = composite_loss with η = OptimOptions::eta.
#pragma once

#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

#include "model/composite_model.h"
#include "train/train_options.h"

namespace episodic {

struct RecipeOutput {
  LossParts loss;               ///< scalars; total is differentiable
  ModelOutput out;              ///< what the model produced
  torch::Tensor target_in;      ///< [B, frames_in, C, H, W]: what out.recon is scored against
  torch::Tensor target_future;  ///< [B, frames_out, C, H, W]: what out.pred is scored against
};

class Recipe {
 public:
  virtual ~Recipe() = default;
  virtual std::string name() const = 0;
  /// clips: [B, T, C, H, W] float32 in [0,1], T ≥ frames_in + frames_out of
  /// the model. Runs the model in whatever mode it is in (train/eval).
  virtual RecipeOutput run(CompositeModel& model, const torch::Tensor& clips) const = 0;
};

/// Throws Error listing recipe_names() for an unknown name.
std::unique_ptr<Recipe> make_recipe(const std::string& name, const OptimOptions& optim);
std::vector<std::string> recipe_names();

}  // namespace episodic

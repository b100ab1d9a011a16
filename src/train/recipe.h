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
// New recipes are added as further Recipe subclasses (or motion_recipes() entries)
// registered in make_recipe() — the trainer, the loader and the checkpoint
// format stay as they are. A recipe stays registered only while it wins or
// anchors a row of the recipe bench's table.
//
// Recipes (docs/recipes.md compares them by measurement; the recipes
// retired from this list, with their last figures, are in its appendix, and
// their names give an Error naming the replacement):
// "paper": input = frames [0, frames_in), targets = the same frames for the
//   reconstruction decoder and frames [frames_in, frames_in + frames_out) for
//   the prediction decoder; loss = composite_loss with η = OptimOptions::eta.
//   The paper's recipe, kept exactly for reproduction.
// "motion-neighbours": the label-free recipe of the main job.
//   - The decoders read V standardised per dimension (ModelOptions::
//     decoder_input_norm "batch"; the stored latent is V as it is).
//   - The encoder reads per-frame standardised frames (input_norm "frame":
//     exposure and white-balance drift removed), and its motion stack only
//     their temporal differences (encoder_input "diff"): the static scene
//     never enters the convolutional stages.
//   - The decoders read the last observed frame besides V (decoder_context
//     "last-frame", MCnet's content/motion split) and draw the raw frames as
//     that frame plus a residual, so copying the last frame is where they
//     start and V only has to carry the change.
//   - A contrastive term, kContrastWeight · InfoNCE (temperature
//     kContrastTemperature): each clip's latent must pick out the latent of
//     its own augmented copy (contrastive_view(): background erasing,
//     colour and exposure jitter, zoom, shift, shake, noise; never a flip or
//     a reversal) among the other clips' copies and two hard negatives of its
//     own, the copy played backwards and the copy with its frames shuffled.
//   - A supervised contrastive term (kLabelContrastWeight ·
//     supervised_contrast(), Khosla et al. 2020) whose positives are each
//     clip's mutual nearest neighbours by the per-frame standardised frame
//     differences (CoCLR's positives mined from a second view;
//     Recipe::neighbour_positives(), train/pseudo_labels.h): every batch is
//     half clips, half one neighbour of each. It reads no label.
// "motion-label": the labelled recipe. As "motion-neighbours" but with the
//   dataset's classes as the supervised term's positives (every clip of the
//   same class; needs_labels()) in place of the mined neighbours. Memorize,
//   recall and eval use the model as any other, without labels. (Models of
//   the recipe before this design, with a coarse colour path and decoders
//   that also emit the differences, load and run as they were: their
//   options are in the checkpoint.)
#pragma once

#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

#include "model/composite_loss.h"
#include "model/composite_model.h"
#include "train/train_options.h"

namespace episodic {

/// The weight of the loss terms on the temporal differences of the outputs
/// (LossOptions::diff_weight) of the recipes beside "paper".
constexpr double kMotionDiffWeight = 1.0;

/// Weight and temperature of the InfoNCE term.
constexpr double kContrastWeight = 0.3;
constexpr double kContrastTemperature = 0.1;

/// Weight of the supervised contrastive term (temperature kContrastTemperature).
constexpr double kLabelContrastWeight = 0.3;

/// "motion-neighbours": each clip's positives are its mutual top-k neighbours
/// by the motion descriptor (k = kNeighbourPositives).
constexpr int64_t kNeighbourPositives = 3;
/// "motion-neighbours": channels of the decoders' content path.
constexpr int64_t kContextChannels = 16;

/// The positive view of the InfoNCE term for input frames [B, T, C, H, W] in
/// [0, 1] (same shape out, in [0, 1]): per clip, a random frame of the clip
/// blended into every frame with weight U(0, 0.3) (background erasing),
/// per-channel gain U(0.75, 1.25) and offset U(−0.1, 0.1), an exposure ramp of
/// up to ±15 % over the clip, a zoom of U(0.85, 1) and a shift of up to 6 % of
/// the frame, per-frame shake of up to 1.5 %, and Gaussian noise σ 0.02. The
/// motion's direction and order are kept. Uses torch's global generator.
torch::Tensor contrastive_view(const torch::Tensor& frames);

/// InfoNCE of anchors [B, D] against positives [B, D] (row i is i's positive;
/// the other rows its negatives) and any number of per-row hard negatives
/// [B, D] each; cosine similarity / temperature. Scalar, differentiable.
torch::Tensor info_nce(const torch::Tensor& anchor, const torch::Tensor& positive,
                       const std::vector<torch::Tensor>& hard_negatives, double temperature);

/// Supervised contrastive loss (Khosla et al., NeurIPS 2020, the L_out form)
/// of latents [N, D] with class labels [N] (int64; < 0 = unlabelled): for each
/// labelled row i with at least one other row of its class, the mean over
/// those rows p of −log softmax_{a ≠ i}(cos(z_i, z_a) / temperature) at p,
/// averaged over such rows. Unlabelled rows are negatives of every row and
/// anchors of none. A differentiable zero when no row has a positive.
torch::Tensor supervised_contrast(const torch::Tensor& latents, const torch::Tensor& labels,
                                  double temperature);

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
  /// the model; labels: [B] int64 class indices (< 0 = unlabelled), or
  /// undefined when the clips' classes are not known. Runs the model in
  /// whatever mode it is in (train/eval). A recipe that needs_labels() throws
  /// Error when labels are undefined.
  virtual RecipeOutput run(CompositeModel& model, const torch::Tensor& clips,
                           const torch::Tensor& labels = torch::Tensor()) const = 0;
  /// Whether run() uses the clips' class labels (a supervised term): the
  /// trainer then requires a label on every training clip.
  virtual bool needs_labels() const { return false; }
  /// k > 0: run() wants pairs of neighbours in place of labels. The trainer
  /// finds each training clip's mutual k nearest neighbours by the motion
  /// descriptor (train/pseudo_labels.h mutual_neighbours) before the first
  /// step, fills the second half of every batch with one neighbour of each
  /// clip of the first half, and labels each pair with a number of its own
  /// (clips without a neighbour, and every validation clip: -1); 0: none.
  virtual int64_t neighbour_positives() const { return 0; }
  /// Whether run_in_parts() can split this recipe's batches for `model`:
  /// "paper" where its decoders do not standardise V over the batch
  /// (decoder_input_norm "batch"); the motion recipes always.
  virtual bool runs_in_parts(const CompositeModel& model) const;
  /// run() and the backward of its loss, with the batch of `clips` (and
  /// `labels`, undefined or [B]) in `parts` consecutive slices, sizes as
  /// equal as they can be. Each part's work runs on a thread of its own
  /// (the first on the calling thread) with one intra-op thread, and its
  /// random draws come from a ScopedThreadGenerator seeded from the calling
  /// thread's model_generator(), so a seeded run repeats. Accumulates into
  /// every parameter's grad the gradient of the whole batch's loss: the
  /// same as r.loss.total.backward() after run(), to float rounding, but
  /// for the dropout masks and noise, which are drawn per part. How:
  /// - "paper" (a loss that is the mean of each clip's): each part runs
  ///   run() and its gradient, weighted by its share of the batch.
  /// - the motion recipes: their contrastive terms and V's standardisation
  ///   compare the clips of the batch, so the step is staged. The parts
  ///   encode their clips and the three views (drawn for the whole batch on
  ///   this thread first), this thread computes the coupled terms and
  ///   standardises V over the whole batch, the parts decode and score their
  ///   clips, this thread takes the coupled terms' gradient back to the
  ///   latents, and the parts take it through their encoders.
  /// Returns the whole batch's losses, detached (out and targets undefined).
  /// parts 1: run() and backward() on this thread. An Error in a part is
  /// rethrown here once all parts have finished. Needs 1 ≤ parts ≤ B, and
  /// runs_in_parts(model) when parts > 1.
  RecipeOutput run_in_parts(CompositeModel& model, const torch::Tensor& clips, const torch::Tensor& labels,
                            int64_t parts) const;
  /// Changes the model's hyper-parameters the recipe needs (e.g. the
  /// encoder's input channels) before the network is built; they are stored
  /// in the checkpoint, so memorize / recall / eval need no recipe.
  virtual void adapt(ModelOptions& /*options*/) const {}

 protected:
  /// run_in_parts() for 2 ≤ parts ≤ B, its arguments checked: the per-clip
  /// way ("paper"); the motion recipes stage theirs.
  virtual RecipeOutput parted_step(CompositeModel& model, const torch::Tensor& clips,
                                   const torch::Tensor& labels, int64_t parts) const;
};

/// Training with a batch split over threads. A small network's training
/// step is many small ops: split over intra-op threads, one thread mostly
/// waits for the other (docs/model.md, "Batch parts on threads"). The
/// trainer then runs its batch with Recipe::run_in_parts.
///
/// The number of parts for a step of `batch` clips with `threads` threads:
/// min(threads, batch) where the recipe runs_in_parts(model), the model is
/// on the CPU, and a part's training work is at most kMaxPartTrainGflop;
/// else 1.
constexpr double kMaxPartTrainGflop = 8.0;
int64_t batch_parts(const Recipe& recipe, const CompositeModel& model, int64_t batch, int threads);

/// Throws Error listing recipe_names() for an unknown name, and one naming
/// the replacement for a retired recipe.
std::unique_ptr<Recipe> make_recipe(const std::string& name, const OptimOptions& optim);
std::vector<std::string> recipe_names();

}  // namespace episodic

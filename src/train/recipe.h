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
// Recipes (docs/training.md compares them by measurement):
// "paper": input = frames [0, frames_in), targets = the same frames for the
// reconstruction decoder and frames [frames_in, frames_in + frames_out) for
// the prediction decoder; loss = composite_loss with η = OptimOptions::eta.
// "fast": as "paper", but the decoders read V standardised per dimension
//   (ModelOptions::decoder_input_norm "batch"; the stored latent is V as it
//   is), for budgets of minutes instead of days.
// "fast-2speed": "fast" with the two-speed optimiser of EncoderSchedule
//   (encoder frozen for kFastEncoderWarmupSteps, then at kFastEncoderLrScale
//   of the decoders' rate).
// "motion-loss": as "fast", but every pixel's squared errors are weighted by
//   motion_weights(): pixels that change count 1 + λ times (λ = kMotionWeight),
//   against the background bias of a plain reconstruction loss.
// "diff-input": as "fast", but the encoder also reads the temporal
//   differences of its frames (ModelOptions::encoder_input "frames+diff").
// "motion": "fast" with both.
// "motion-targets": "fast", and the encoder reads the differences as in
//   "diff-input", and both decoders also emit the temporal differences of
//   their frames (ModelOptions::decoder_output "frames+diff"), scored with
//   the same loss: targets in which the static background is zero, so the
//   latent must describe what moves (the paper's own suggestion of a
//   background-robust target). Differences are scaled by kMotionDiffScale.
// "motion-colour": "motion-targets" with the coarse colour path in its own
//   colour state (ModelOptions::coarse_grid = kColourGrid, colour_units =
//   kColourUnits, colour_weight = kColourWeight): the frames' kColourGrid²
//   cell means feed a small colour LSTM beside the motion stack, and each
//   decoder adds a coarse image made from its own colour LSTM to its output.
//   So the latent also keeps the colours that the layer norms of the
//   convolutional stages remove, in a part of V of its own that counts
//   kColourWeight² as much in cosine matching.
// "motion-colour-norm": "motion-colour" on per-frame standardised clips
//   (ModelOptions::input_norm "frame", and the targets standardised alike):
//   exposure and white-balance drift within a clip leave the input, the
//   differences and the targets.
// "motion-contrast": "motion-colour-norm" plus a contrastive term beside the
//   reconstruction loss, kContrastWeight · InfoNCE (temperature
//   kContrastTemperature) on the encoder's latents: each clip's latent must
//   pick out the latent of its own augmented copy (contrastive_view():
//   background erasing — a random frame of the clip blended into every frame
//   —, colour and exposure jitter, a small zoom and shift with per-frame
//   shake, noise; never a flip or a reversal) among the other clips' copies
//   and two hard negatives of its own: the copy played backwards and the
//   copy with its frames shuffled (the scene kept, the motion changed).
// "motion-swap": "motion-contrast" whose positive view also has another
//   clip's background (background_swap(): the clip's temporal median replaced
//   by that of another clip of the batch, as FAME, CVPR 2022, pastes the
//   moving foreground on another video): the positive shares only what moves
//   with its anchor, and the clip whose background it now carries is among
//   the negatives, so matching by the scene is penalised.
// "motion-diff": "motion-contrast" whose motion stack reads only the
//   differences of the standardised frames (ModelOptions::encoder_input
//   "diff"): the static scene never enters the convolutional stages, so the
//   motion state cannot match by background; the colour path still reads the
//   frames (the decoders draw the scene from it), at colour_weight
//   kDiffColourWeight in V.
// "motion-label": "motion-diff" plus a supervised contrastive term
//   (kLabelContrastWeight · supervised_contrast(), Khosla et al., NeurIPS
//   2020) over the batch's latents and those of their positive views: every
//   clip of the same class is a positive, so clips of one action come
//   together whatever their scene or object. It trains on the training
//   split's class labels (needs_labels()); memorize, recall and eval use the
//   model as any other, without labels.
// "motion-content": "motion-label" without labels, and decoders that start
//   from the last frame. The supervised term's classes are kPseudoClasses
//   clusters of the training clips' per-frame standardised frame differences
//   (train/pseudo_labels.h, DeepCluster's idea with the hand-made motion
//   descriptor as the clustering), found by the trainer before the first
//   step; it reads no label. No colour path: the decoders read the last
//   observed frame besides V (ModelOptions::decoder_context "last-frame",
//   MCnet's content/motion split) and draw the raw frames as that frame plus
//   a residual, so copying the last frame is where they start and V only has
//   to carry the change.
// "motion-neighbours": the label-free recipe of the main job: "motion-content"
//   whose supervised term's positives are not clusters but each clip's mutual
//   nearest neighbours by the same descriptor (CoCLR's positives mined from a
//   second view; Recipe::neighbour_positives()): every batch is half clips,
//   half one neighbour of each, and a pair is the only positive the term
//   knows. Mutual neighbours are of one class about 2.7 times as often as
//   the clusters' members (docs/recipes.md). It reads no label.
#pragma once

#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

#include "model/composite_loss.h"
#include "model/composite_model.h"
#include "train/train_options.h"

namespace episodic {

/// λ of the motion-weighted loss.
constexpr double kMotionWeight = 20.0;
/// "motion-targets": the scale of the temporal differences the network reads
/// and emits (ModelOptions::diff_scale) and the weight of their loss terms
/// (LossOptions::diff_weight).
constexpr double kMotionDiffScale = 5.0;
constexpr double kMotionDiffWeight = 1.0;
/// "motion-colour": the grid of the coarse colour path (ModelOptions::coarse_grid).
constexpr int64_t kColourGrid = 4;
/// "motion-colour": units of the colour LSTM (ModelOptions::colour_units).
constexpr int64_t kColourUnits = 128;
/// "motion-colour": the colour state's factor in V (ModelOptions::colour_weight).
constexpr double kColourWeight = 0.3;
/// "motion-diff": the colour state's factor in V. Its motion state ignores the
/// scene, so matching should not bring the scene back through the colours.
constexpr double kDiffColourWeight = 0.1;

/// "motion-contrast": weight and temperature of the InfoNCE term.
constexpr double kContrastWeight = 0.3;
constexpr double kContrastTemperature = 0.1;

/// "motion-label": weight of the supervised contrastive term (temperature
/// kContrastTemperature).
constexpr double kLabelContrastWeight = 0.3;

/// "motion-content": the number of pseudo-classes. More
/// than the classes a user is likely to have in one memory's training set
/// (over-clustering, as DeepCluster does): a class split in two costs the
/// contrastive term little, two classes merged into one cost it their
/// difference.
constexpr int64_t kPseudoClasses = 24;
/// "motion-neighbours": each clip's positives are its mutual top-k neighbours
/// by the motion descriptor (k = kNeighbourPositives).
constexpr int64_t kNeighbourPositives = 3;
/// "motion-content": channels of the decoders' content path.
constexpr int64_t kContextChannels = 16;

/// The positive view of "motion-contrast" for input frames [B, T, C, H, W] in
/// [0, 1] (same shape out, in [0, 1]): per clip, a random frame of the clip
/// blended into every frame with weight U(0, 0.3) (background erasing),
/// per-channel gain U(0.75, 1.25) and offset U(−0.1, 0.1), an exposure ramp of
/// up to ±15 % over the clip, a zoom of U(0.85, 1) and a shift of up to 6 % of
/// the frame, per-frame shake of up to 1.5 %, and Gaussian noise σ 0.02. The
/// motion's direction and order are kept. Uses torch's global generator.
torch::Tensor contrastive_view(const torch::Tensor& frames);

/// Frames [B, T, C, H, W] (B ≥ 2) with each clip's static part exchanged:
/// x_i − median_t(x_i) + median_t(x_j), j = (i + k) mod B for one random
/// k ∈ [1, B): what moves in clip i on the still scene of clip j. Same shape,
/// clamped to [0, 1]. Uses torch's global generator.
torch::Tensor background_swap(const torch::Tensor& frames);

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

/// The encoder's learning rate: 0 for the first `warmup_steps` (the decoders
/// learn to read the untrained encoder's latents), then lr · `lr_scale`.
/// Trained jointly at one rate from the start, the encoder of this network
/// collapses its latents to one point within a few hundred steps (the
/// decoders then emit the mean frame for every clip); measured in
/// docs/recipes.md.
struct EncoderSchedule {
  int64_t warmup_steps = 0;
  double lr_scale = 1.0;
  bool two_speed() const { return warmup_steps > 0 || lr_scale != 1.0; }
  /// Learning rate of the encoder at `step` when the decoders use `lr`.
  double encoder_lr(double lr, int64_t step) const { return step < warmup_steps ? 0.0 : lr * lr_scale; }
};
constexpr int64_t kFastEncoderWarmupSteps = 200;
constexpr double kFastEncoderLrScale = 0.1;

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
  /// k > 0: run() wants pseudo-classes in place of labels, k clusters of the
  /// training clips' motion (train/pseudo_labels.h) that the trainer finds
  /// before the first step without reading any label; 0: none.
  virtual int64_t pseudo_classes() const { return 0; }
  /// k > 0: run() wants pairs of neighbours in place of labels. The trainer
  /// finds each training clip's mutual k nearest neighbours by the motion
  /// descriptor (train/pseudo_labels.h mutual_neighbours) before the first
  /// step, fills the second half of every batch with one neighbour of each
  /// clip of the first half, and labels each pair with a number of its own
  /// (clips without a neighbour, and every validation clip: -1); 0: none.
  virtual int64_t neighbour_positives() const { return 0; }
  /// Changes the model's hyper-parameters the recipe needs (e.g. the
  /// encoder's input channels) before the network is built; they are stored
  /// in the checkpoint, so memorize / recall / eval need no recipe.
  virtual void adapt(ModelOptions& /*options*/) const {}
  /// How fast the encoder learns relative to the decoders (see
  /// EncoderSchedule). The paper: at the same rate from the first step.
  virtual EncoderSchedule encoder_schedule() const { return {}; }
};

/// Per-pixel loss weights 1 + λ·m for clips [B, T, C, H, W] → [B, T, 1, H, W]:
/// m is the largest absolute change over the channels into or out of frame t
/// (between neighbouring frames), spread by a 3×3 max filter.
torch::Tensor motion_weights(const torch::Tensor& clips, double lambda = kMotionWeight);

/// Throws Error listing recipe_names() for an unknown name.
std::unique_ptr<Recipe> make_recipe(const std::string& name, const OptimOptions& optim);
std::vector<std::string> recipe_names();

}  // namespace episodic

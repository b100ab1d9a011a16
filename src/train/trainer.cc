#include "train/trainer.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <memory>
#include <optional>

#include <unistd.h>

#include "model/checkpoint.h"
#include "model/clip_tensor.h"
#include "model/composite_model.h"
#include "model/device.h"
#include "model/fused_ops.h"
#include "train/batch_loader.h"
#include "train/data_parallel.h"
#include "train/metrics_log.h"
#include "train/pseudo_labels.h"
#include "train/recipe.h"
#include "train/run_dir.h"
#include "util/stop_signal.h"
#include "train/training_chart.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/progress.h"
#include "util/psnr.h"
#include "util/random.h"
#include "util/strings.h"

namespace episodic {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

/// [B, T, H, W, 3] uint8 → [B, T, 3, H, W] float32 in [0,1] on `device`.
torch::Tensor batch_tensor(std::vector<uint8_t>& rgb, int64_t b, const ClipSource& src,
                           const torch::Device& device) {
  return bytes_to_batch(rgb.data(), b, src.frames(), src.height(), src.width(), device);
}

int64_t count_parameters(torch::nn::Module& m) {
  int64_t n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}


/// Moves Adam's state to the device of the parameters (a loaded archive puts
/// it on the CPU).
void optimizer_state_to(torch::optim::Adam& opt, const torch::Device& device) {
  for (auto& kv : opt.state()) {
    auto& s = static_cast<torch::optim::AdamParamState&>(*kv.second);
    s.exp_avg(s.exp_avg().to(device));
    s.exp_avg_sq(s.exp_avg_sq().to(device));
    if (s.max_exp_avg_sq().defined()) s.max_exp_avg_sq(s.max_exp_avg_sq().to(device));
  }
}


class Trainer {
 public:
  Trainer(const TrainOptions& opt, const TrainingData& data, const TrainHooks& hooks, DataParallel& dp)
      : opt_(opt), data_(data), hooks_(hooks), run_(opt.out), device_(parse_device(opt.device)), dp_(dp) {}

  TrainSummary run();

 private:
  void log(const std::string& line) const;
  void start_or_resume();
  std::unique_ptr<torch::optim::Adam> make_optimizer(const torch::optim::AdamOptions& adam);
  void load_initial_weights();
  ValMetrics validate(int64_t step);
  void write_checkpoint(int64_t step, int64_t epoch);
  /// The checkpoint to resume, on every rank (rank 0 sends it; `latest` is
  /// filled in on the others).
  Checkpoint load_resume_checkpoint(std::optional<CheckpointFile>& latest);
  void refresh_latent_statistics();
  /// This rank's share of `clips`: every world_size-th, from its rank.
  std::vector<size_t> rank_share(const std::vector<size_t>& clips) const;
  /// Reads `clips` in batches of opt_.batch and calls fn(x, b, y) with
  /// x [b, T, C, H, W] float32 on the device and y their labels().
  void for_each_batch(
      const std::vector<size_t>& clips,
      const std::function<void(const torch::Tensor&, int64_t, const torch::Tensor&)>& fn) const;
  /// The class labels of source clips `clips`: [n] int64, -1 where unlabelled
  /// (and everywhere when the recipe pairs neighbours).
  torch::Tensor labels(const std::vector<size_t>& clips) const;
  /// Recipe::neighbour_positives(): each training clip's mutual `k` nearest
  /// neighbours by the motion descriptor, into neighbours_.
  void find_neighbours(int64_t k);
  /// The motion descriptors (train/pseudo_labels.h) of the training clips, in
  /// train_indices() order, at descriptor_size()² (half the model's frames).
  torch::Tensor train_descriptors() const;
  int64_t descriptor_size() const;
  /// Fills the second half of `batch` with one neighbour of each clip of the
  /// first half (drawn from mix_seed(seed, step)) and returns the pair labels
  /// [size] int64: pair p's two clips are p, a clip without a neighbour -1.
  torch::Tensor pair_with_neighbours(Batch& batch) const;
  /// Throws the divergence error for a non-finite `what` (the loss, the gradient norm).
  [[noreturn]] void diverged(const std::string& what, double value) const;
  json train_state(int64_t step, int64_t epoch) const;

  /// Training losses summed since the last metrics line.
  struct LossWindow {
    double loss = 0, recon = 0, pred = 0;
    int64_t steps = 0;
    Clock::time_point start = Clock::now();
  };
  /// The steps the run stops at (0 = no step limit): --steps, or --epochs of
  /// the loader's epochs, whichever comes first.
  int64_t total_steps(const BatchLoader& loader) const;
  /// One optimiser step on `x` (labels `y`) at learning rate `lr`; returns the loss parts.
  RecipeOutput train_step(const torch::Tensor& x, const torch::Tensor& y, double lr);
  /// Averages `w` over the ranks, records it as the last training loss and
  /// appends a "train" metrics record (clips/s over the window when `timed`,
  /// else 0); empties the window.
  void flush_train_window(LossWindow& w, int64_t epoch, double lr, bool timed);
  /// Validates at the current step, records and logs the result.
  void validate_and_log();
  /// After the loop: the last window, validation and checkpoint where the
  /// loop did not just make them, model.pt and the chart.
  void finish(LossWindow& w, int64_t epoch, int64_t last_val_step, int64_t last_ckpt_step);

  const TrainOptions& opt_;
  const TrainingData& data_;
  TrainHooks hooks_;
  RunDir run_;
  torch::Device device_;
  DataParallel& dp_;
  ModelOptions model_options_;
  CompositeModel model_{nullptr};
  std::unique_ptr<torch::optim::Adam> optimizer_;
  std::unique_ptr<Recipe> recipe_;
  int64_t parts_for_batch_ = -1, parts_ = 1;     ///< batch_parts for batches of parts_for_batch_ clips
  std::vector<std::vector<size_t>> neighbours_;  ///< per source clip, when the recipe pairs neighbours
  std::unique_ptr<MetricsLog> metrics_;
  int64_t step_ = 0;
  int64_t stats_step_ = -1;      ///< step of the last refresh_latent_statistics()
  double elapsed_before_s_ = 0;  ///< training time of earlier sessions
  Clock::time_point session_start_;
  TrainSummary summary_;
};

void Trainer::log(const std::string& line) const {
  if (hooks_.quiet || !dp_.is_main()) return;
  if (stderr_is_tty()) std::fprintf(stderr, "\r\033[K%s\n", line.c_str());
  else std::fprintf(stderr, "%s\n", line.c_str());
}

json Trainer::train_state(int64_t step, int64_t epoch) const {
  return {{"train_state_version", kTrainStateVersion},
          {"recipe", opt_.recipe},
          {"freeze_encoder", opt_.freeze_encoder},
          {"step", step},
          {"epoch", epoch},
          {"seed", opt_.seed},
          {"rng",
           "per step: torch::manual_seed(mix_seed(mix_seed(seed, step), rank)); "
           "data order: epoch_permutation(train clips, seed, epoch)"},
          {"world_size", dp_.world_size()},
          {"global_batch", opt_.batch * dp_.world_size()},
          {"lr", learning_rate(opt_.optim, step)},
          {"elapsed_s", elapsed_before_s_ + seconds_since(session_start_)},
          {"options", json::parse(train_options_to_json(opt_))},
          {"data", data_.describe()}};
}

// decoder_input_norm "batch": before the model is scored or saved, eval
// mode's statistics of V become those of the current encoder on up to
// kLatentStatisticsClips training clips spread over the split (every rank
// encodes its share; the sums are all-reduced, so all ranks agree). Only eval
// mode reads them, so the training trajectory does not change.
constexpr size_t kLatentStatisticsClips = 512;

std::vector<size_t> Trainer::rank_share(const std::vector<size_t>& clips) const {
  std::vector<size_t> mine;
  for (size_t k = static_cast<size_t>(dp_.rank()); k < clips.size(); k += dp_.world_size())
    mine.push_back(clips[k]);
  return mine;
}

torch::Tensor Trainer::labels(const std::vector<size_t>& clips) const {
  // A recipe that pairs neighbours reads no class at all: -1 everywhere (its
  // training pairs come from pair_with_neighbours).
  if (!neighbours_.empty()) return torch::full({static_cast<int64_t>(clips.size())}, -1, torch::kLong);
  const std::vector<int>& from = data_.labels();
  std::vector<int64_t> y;
  y.reserve(clips.size());
  for (size_t i : clips) y.push_back(from[i]);
  return torch::tensor(y, torch::kLong);
}

int64_t Trainer::descriptor_size() const { return std::max<int64_t>(1, model_options_.image_size() / 2); }

torch::Tensor Trainer::train_descriptors() const {
  const int64_t fi = model_options_.frames_in(), size = descriptor_size();
  std::vector<torch::Tensor> parts;
  torch::NoGradGuard ng;
  for_each_batch(data_.train_indices(), [&](const torch::Tensor& x, int64_t, const torch::Tensor&) {
    parts.push_back(motion_descriptors(x.narrow(1, 0, fi), size));
  });
  return torch::cat(parts, 0);
}

void Trainer::find_neighbours(int64_t k) {
  const auto& train = data_.train_indices();
  const int64_t size = descriptor_size();
  const torch::Tensor descriptors = train_descriptors();
  const auto nb = mutual_neighbours(descriptors, k);
  neighbours_.assign(data_.source().size(), {});
  size_t with = 0, pairs = 0, same = 0, labelled = 0;
  for (size_t r = 0; r < train.size(); ++r) {
    for (int64_t j : nb[r]) {
      const size_t a = train[r], b = train[static_cast<size_t>(j)];
      neighbours_[a].push_back(b);
      if (data_.labels()[a] >= 0 && data_.labels()[b] >= 0)
        ++labelled, same += data_.labels()[a] == data_.labels()[b];
    }
    with += !nb[r].empty();
    pairs += nb[r].size();
  }
  if (with == 0)
    throw Error("recipe '" + opt_.recipe + "': no training clip of " + data_.description() +
                " has a mutual neighbour by its motion (are the clips still?)");
  if (!dp_.is_main()) return;
  std::string msg = "neighbour positives: " + std::to_string(with) + " of the " +
                    std::to_string(train.size()) + " training clips have mutual top-" + std::to_string(k) +
                    " neighbours by their standardised frame differences (" + std::to_string(size) +
                    "², no labels read), " + std::to_string(pairs / 2) + " pairs";
  if (labelled > 0)
    msg += "; of one class in the dataset's labels (not used in training): " +
           format("%.1f", 100.0 * static_cast<double>(same) / static_cast<double>(labelled)) + " %";
  log(msg);
}

torch::Tensor Trainer::pair_with_neighbours(Batch& batch) const {
  const int64_t b = batch.size, half = b / 2;
  std::vector<int64_t> y(static_cast<size_t>(b), -1);
  const ClipSource& src = data_.source();
  const size_t bytes = src.clip_bytes();
  SplitMix64 rng(
      mix_seed(mix_seed(opt_.seed, 0x6e65696768ULL), static_cast<uint64_t>(step_) * 1024 + dp_.rank()));
  for (int64_t i = 0; i < half; ++i) {
    const auto& nb = neighbours_[batch.indices[static_cast<size_t>(i)]];
    if (nb.empty()) continue;  // the slot keeps the loader's clip, both unpaired
    const size_t partner = nb[uniform_below(nb.size(), rng)];
    src.read_into(partner, batch.rgb.data() + bytes * static_cast<size_t>(half + i));
    batch.indices[static_cast<size_t>(half + i)] = partner;
    y[static_cast<size_t>(i)] = y[static_cast<size_t>(half + i)] = i;
  }
  return torch::tensor(y, torch::kLong);
}

void Trainer::for_each_batch(
    const std::vector<size_t>& clips,
    const std::function<void(const torch::Tensor&, int64_t, const torch::Tensor&)>& fn) const {
  const ClipSource& src = data_.source();
  std::vector<uint8_t> buf;
  for (size_t first = 0; first < clips.size(); first += static_cast<size_t>(opt_.batch)) {
    const int64_t b = std::min<int64_t>(opt_.batch, static_cast<int64_t>(clips.size() - first));
    buf.resize(src.clip_bytes() * static_cast<size_t>(b));
    for (int64_t k = 0; k < b; ++k) src.read_into(clips[first + k], buf.data() + src.clip_bytes() * k);
    fn(batch_tensor(buf, b, src, device_), b,
       labels({clips.begin() + static_cast<std::ptrdiff_t>(first),
               clips.begin() + static_cast<std::ptrdiff_t>(first) + b}));
  }
}

void Trainer::diverged(const std::string& what, double value) const {
  throw Error("training diverged: the " + what + " is " + std::to_string(value) + " at step " +
              std::to_string(step_) +
              (summary_.checkpoint.empty() ? std::string()
                                           : " (last checkpoint " + summary_.checkpoint.string() + ")"));
}
void Trainer::refresh_latent_statistics() {
  if (!model_->latent_norm || stats_step_ == step_) return;
  stats_step_ = step_;
  const auto& train = data_.train_indices();
  const size_t n = std::min(kLatentStatisticsClips, train.size());
  if (n < 2) return;
  std::vector<size_t> spread(n);
  for (size_t k = 0; k < n; ++k) spread[k] = train[k * train.size() / n];
  const int64_t d = model_options_.latent_dim(), fi = model_options_.frames_in();
  torch::Tensor sums = torch::zeros({1 + 2 * d}, torch::kFloat64);  // count, Σv, Σv²
  model_->eval();
  {
    torch::NoGradGuard no_grad;
    for_each_batch(rank_share(spread), [&](const torch::Tensor& x, int64_t b, const torch::Tensor&) {
      torch::Tensor v = model_->encode(x.narrow(1, 0, fi)).to(torch::kCPU, torch::kFloat64);
      sums += torch::cat(
          {torch::tensor({static_cast<double>(b)}, torch::kFloat64), v.sum(0), v.pow(2).sum(0)});
    });
  }
  model_->train();
  dp_.all_reduce_sum(sums);
  const double count = sums[0].item<double>();
  torch::Tensor mean = sums.narrow(0, 1, d) / count;
  torch::Tensor var = ((sums.narrow(0, 1 + d, d) - count * mean.pow(2)) / (count - 1)).clamp_min(0);
  model_->set_latent_statistics(mean, var);
}

Checkpoint Trainer::load_resume_checkpoint(std::optional<CheckpointFile>& latest) {
  if (dp_.world_size() == 1) return load_checkpoint(latest->path, device_);
  // Rank 0 reads the file and sends its bytes; the others load them from a
  // private temporary file, so they need no access to RUN_DIR.
  std::string bytes;
  std::optional<Checkpoint> mine;
  if (dp_.is_main()) {
    mine = load_checkpoint(latest->path, device_);  // a damaged file fails here, named
    bytes = std::to_string(latest->step) + "\n" + latest->path.string() + "\n" + read_file(latest->path);
  }
  dp_.broadcast_bytes(bytes);
  if (mine) return std::move(*mine);
  const size_t a = bytes.find('\n'), b = bytes.find('\n', a + 1);
  EPISODIC_CHECK(a != std::string::npos && b != std::string::npos, "checkpoint broadcast");
  latest = CheckpointFile{std::stoll(bytes.substr(0, a)), bytes.substr(a + 1, b - a - 1)};
  const fs::path tmp = fs::temp_directory_path() / ("episodic-resume-" + std::to_string(::getpid()) +
                                                    "-rank" + std::to_string(dp_.rank()) + ".pt");
  write_file_atomic(tmp, bytes.substr(b + 1));
  std::error_code ec;
  try {
    Checkpoint c = load_checkpoint(tmp, device_);
    fs::remove(tmp, ec);
    return c;
  } catch (...) {
    fs::remove(tmp, ec);
    throw;
  }
}

void Trainer::write_checkpoint(int64_t step, int64_t epoch) {
  if (!dp_.is_main()) return;
  const fs::path path = run_.checkpoint_path(step);
  save_checkpoint(path, model_, optimizer_.get(), step, train_state(step, epoch).dump());
  run_.prune_checkpoints(opt_.schedule.keep_checkpoints);
  summary_.checkpoint = path;
}

// One parameter group, as the paper trains; without the encoder's
// parameters when it is frozen (they then take no gradient either).
std::unique_ptr<torch::optim::Adam> Trainer::make_optimizer(const torch::optim::AdamOptions& adam) {
  if (!opt_.freeze_encoder) return std::make_unique<torch::optim::Adam>(model_->parameters(), adam);
  for (auto& p : model_->encoder->parameters()) p.set_requires_grad(false);
  std::vector<torch::Tensor> trained;
  for (const auto& p : model_->parameters())
    if (p.requires_grad()) trained.push_back(p);
  return std::make_unique<torch::optim::Adam>(trained, adam);
}

// The weights of opt_.init_from, copied into the fresh model: every
// parameter and buffer, by name and shape.
void Trainer::load_initial_weights() {
  const std::string where = opt_.init_from.string();
  Checkpoint c = load_checkpoint(opt_.init_from);
  torch::NoGradGuard no_grad;
  auto copy_all = [&](const torch::OrderedDict<std::string, torch::Tensor>& from,
                      torch::OrderedDict<std::string, torch::Tensor> to, const char* what) {
    if (from.size() != to.size())
      throw Error("--init-from '" + where + "': its network has " + std::to_string(from.size()) + " " + what +
                  ", preset '" + opt_.preset + "' has " + std::to_string(to.size()) +
                  " (start from a model of the same preset)");
    for (auto& item : to) {
      const torch::Tensor* src = from.find(item.key());
      if (src == nullptr || !src->sizes().equals(item.value().sizes()))
        throw Error("--init-from '" + where + "': " + what + " '" + item.key() + "' " +
                    (src ? "has another shape" : "is missing") + " in its network (preset '" + opt_.preset +
                    "' needs " + c10::str(item.value().sizes()) + ")");
      item.value().copy_(*src);
    }
  };
  copy_all(c.model->named_parameters(true), model_->named_parameters(true), "parameters");
  copy_all(c.model->named_buffers(true), model_->named_buffers(true), "buffers");
  log("starting from the weights of " + where + (opt_.freeze_encoder ? " (encoder frozen)" : ""));
}

void Trainer::start_or_resume() {
  recipe_ = make_recipe(opt_.recipe, opt_.optim);
  if (recipe_->needs_labels()) {
    size_t unlabelled = 0;
    for (size_t i : data_.train_indices()) unlabelled += data_.labels()[i] < 0;
    if (unlabelled > 0)
      throw Error("recipe '" + opt_.recipe + "' trains on class labels, but " + std::to_string(unlabelled) +
                  " of the " + std::to_string(data_.train_indices().size()) + " training clips of " +
                  data_.description() + " have none (label every training clip, or choose a recipe " +
                  "without labels such as motion-neighbours)");
  }
  model_options_ = training_model_options(opt_);
  EPISODIC_CHECK(model_options_.channels() == 3, "preset '" << opt_.preset << "' has "
                                                            << model_options_.channels()
                                                            << " channels; the clip cache holds RGB (3)");
  const int64_t need_frames = model_options_.frames_in() + model_options_.frames_out();
  if (data_.source().frames() < need_frames || data_.source().height() != model_options_.image_size() ||
      data_.source().width() != model_options_.image_size())
    throw Error("the training clips are " + std::to_string(data_.source().frames()) + " frames of " +
                std::to_string(data_.source().width()) + "x" + std::to_string(data_.source().height()) +
                "; preset '" + opt_.preset + "' needs " + std::to_string(need_frames) + " frames of " +
                std::to_string(model_options_.image_size()) + "x" +
                std::to_string(model_options_.image_size()));

  if (recipe_->neighbour_positives() > 0) {
    if (opt_.batch < 2)
      throw Error("recipe '" + opt_.recipe +
                  "' pairs each clip with a neighbour and needs --batch >= 2, got " +
                  std::to_string(opt_.batch));
    find_neighbours(recipe_->neighbour_positives());
  }

  // Only rank 0 looks at RUN_DIR (other ranks may run where it is not).
  std::optional<CheckpointFile> latest;
  if (dp_.is_main()) {
    latest = run_.latest_checkpoint();
    check_run_dir(opt_, latest, fs::exists(run_.metrics_path()));
  }
  dp_.barrier();  // a failure of rank 0's checks reaches the others here

  auto adam_options = torch::optim::AdamOptions(opt_.optim.lr)
                          .betas({opt_.optim.beta1, opt_.optim.beta2})
                          .eps(opt_.optim.eps)
                          .weight_decay(opt_.optim.weight_decay);
  if (opt_.resume) {
    Checkpoint c = load_resume_checkpoint(latest);
    if (c.train_state_json.empty() || !c.optimizer)
      throw Error("checkpoint '" + latest->path.string() +
                  "' holds a model only (no training state); it cannot be resumed");
    check_resumable_model(latest->path.string(), options_to_json(c.options), options_to_json(model_options_));
    check_resumable(latest->path.string(), c.train_state_json, opt_, data_.describe());
    check_checkpoint_step(latest->path.string(), c.step, latest->step);
    model_ = c.model;
    model_->to(device_);
    optimizer_ = make_optimizer(adam_options);
    optimizer_->load(*c.optimizer);
    optimizer_state_to(*optimizer_, device_);
    step_ = c.step;
    elapsed_before_s_ = json::parse(c.train_state_json).value("elapsed_s", 0.0);
    if (dp_.is_main()) {
      const size_t dropped = drop_metrics_after(run_.metrics_path(), step_);
      log("resuming " + latest->path.string() + " at step " + std::to_string(step_) +
          (dropped ? " (dropped " + std::to_string(dropped) + " metric records logged after it)" : ""));
    }
  } else {
    torch::manual_seed(opt_.seed);
    model_ = CompositeModel(model_options_);
    if (!opt_.init_from.empty()) load_initial_weights();
    model_->to(device_);
    dp_.broadcast_parameters(*model_);
    optimizer_ = make_optimizer(adam_options);
  }
  if (dp_.is_main()) {
    fs::create_directories(opt_.out);
    write_file_atomic(run_.options_path(), train_options_to_json(opt_) + "\n");
    metrics_ = std::make_unique<MetricsLog>(run_.metrics_path());
  }
  dp_.barrier();
}

ValMetrics Trainer::validate(int64_t step) {
  const auto& val = data_.val_indices();
  const int64_t fi = model_options_.frames_in(), fo = model_options_.frames_out();
  // Sums over clips: count, 3 losses, then per frame position sum and sum of
  // squares of PSNR for recon (fi), pred (fo), baseline (fi + fo).
  const int64_t n_psnr = 2 * (fi + fo + fi + fo);
  torch::Tensor sums = torch::zeros({4 + n_psnr}, torch::kFloat64);
  model_->eval();
  torch::NoGradGuard no_grad;
  for_each_batch(rank_share(val), [&](const torch::Tensor& x, int64_t b, const torch::Tensor& y) {
    RecipeOutput r = recipe_->run(model_, x, y);
    // util/psnr.h's PSNR per clip and frame, capped at kPsnrCap: [B, T] float64.
    auto psnr = [](const torch::Tensor& out, const torch::Tensor& target) {
      torch::Tensor db =
          (out.clamp(0, 1) - target).pow(2).mean({2, 3, 4}).to(torch::kCPU, torch::kFloat64).contiguous();
      double* v = db.data_ptr<double>();
      for (int64_t i = 0; i < db.numel(); ++i) v[i] = std::min(kPsnrCap, psnr_from_mse(v[i]));
      return db;
    };
    torch::Tensor p_r = psnr(r.out.recon, r.target_in);
    torch::Tensor p_p = psnr(r.out.pred, r.target_future);
    torch::Tensor mean_colour = r.target_in.mean({1, 3, 4}, /*keepdim=*/true);  // [B,1,C,1,1]
    torch::Tensor truth = torch::cat({r.target_in, r.target_future}, 1);
    torch::Tensor p_b = psnr(mean_colour.expand_as(truth), truth);
    torch::Tensor per_frame = torch::cat({p_r, p_p, p_b}, 1);  // [B, 2(fi+fo)]
    torch::Tensor row = torch::cat(
        {torch::tensor({static_cast<double>(b), r.loss.total.item<double>() * b,
                        r.loss.recon.item<double>() * b, r.loss.pred.item<double>() * b},
                       torch::kFloat64),
         per_frame.sum(0), per_frame.pow(2).sum(0)});
    sums += row;
  });
  model_->train();
  dp_.all_reduce_sum(sums);

  ValMetrics m;
  m.step = step;
  auto s = sums.accessor<double, 1>();
  const double n = s[0];
  m.clips = static_cast<int64_t>(n);
  if (n <= 0) return m;
  m.loss = s[1] / n;
  m.loss_recon = s[2] / n;
  m.loss_pred = s[3] / n;
  const int64_t w = fi + fo + fi + fo;
  auto fill = [&](int64_t from, int64_t count, std::vector<double>& mean, std::vector<double>& sd) {
    for (int64_t k = from; k < from + count; ++k) {
      const double mu = s[4 + k] / n;
      mean.push_back(mu);
      sd.push_back(std::sqrt(std::max(0.0, s[4 + w + k] / n - mu * mu)));
    }
  };
  fill(0, fi, m.psnr_recon, m.psnr_recon_std);
  fill(fi, fo, m.psnr_pred, m.psnr_pred_std);
  fill(fi + fo, fi + fo, m.psnr_baseline, m.psnr_baseline_std);
  return m;
}

int64_t Trainer::total_steps(const BatchLoader& loader) const {
  int64_t total = opt_.schedule.steps > 0 ? opt_.schedule.steps : 0;
  if (opt_.schedule.epochs > 0) {
    const auto by_epochs = static_cast<int64_t>(std::ceil(opt_.schedule.epochs * loader.steps_per_epoch()));
    total = total > 0 ? std::min(total, by_epochs) : by_epochs;
  }
  return total;
}

RecipeOutput Trainer::train_step(const torch::Tensor& x, const torch::Tensor& y, double lr) {
  for (auto& group : optimizer_->param_groups())
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
  torch::manual_seed(
      mix_seed(mix_seed(opt_.seed, static_cast<uint64_t>(step_)), static_cast<uint64_t>(dp_.rank())));
  optimizer_->zero_grad();
  // A small network trains faster with the batch in parts, one thread each
  // (recipe.h, batch_parts); the optimiser's step then stays on one thread
  // too, so that no idle intra-op thread spins beside the parts' threads.
  if (x.size(0) != parts_for_batch_) {  // the rule reads the model's layer table: once per batch size
    parts_for_batch_ = x.size(0);
    parts_ = batch_parts(*recipe_, model_, x.size(0), at::get_num_threads());
  }
  const int64_t parts = parts_;
  std::optional<ScopedIntraOpThreads> one_thread;
  if (parts > 1) one_thread.emplace(1);
  RecipeOutput r = recipe_->run_in_parts(model_, x, y, parts);
  const double loss = r.loss.total.item<double>();
  if (!std::isfinite(loss)) diverged("loss", loss);
  dp_.average_gradients(*model_);
  if (opt_.optim.clip_grad_norm > 0) {
    // After the average, so every rank scales its (identical) gradients alike.
    const double norm = torch::nn::utils::clip_grad_norm_(model_->parameters(), opt_.optim.clip_grad_norm);
    if (!std::isfinite(norm)) diverged("gradient norm", norm);
  }
  optimizer_->step();
  ++step_;
  return r;
}

void Trainer::flush_train_window(LossWindow& w, int64_t epoch, double lr, bool timed) {
  torch::Tensor t = torch::tensor({w.loss, w.recon, w.pred, double(w.steps)}, torch::kFloat64);
  dp_.all_reduce_sum(t);
  auto a = t.accessor<double, 1>();
  const double dt = seconds_since(w.start);
  const int64_t global_batch = opt_.batch * dp_.world_size();
  summary_.last_train_loss = a[0] / a[3];
  if (metrics_)
    metrics_->append({{"kind", "train"},
                      {"step", step_},
                      {"epoch", epoch},
                      {"lr", lr},
                      {"loss", a[0] / a[3]},
                      {"loss_recon", a[1] / a[3]},
                      {"loss_pred", a[2] / a[3]},
                      {"clips_per_s", timed && dt > 0 ? w.steps * global_batch / dt : 0.0},
                      {"elapsed_s", elapsed_before_s_ + seconds_since(session_start_)}});
  w = LossWindow{};
}

void Trainer::validate_and_log() {
  ValMetrics m = validate(step_);
  summary_.last_val = m;
  if (metrics_) metrics_->append(m.to_json());
  log("step " + std::to_string(step_) + " validation: loss " + format("%.5f", m.loss) + ", PSNR recon [" +
      join_values(m.psnr_recon, 1) + "] pred [" + join_values(m.psnr_pred, 1) +
      "] dB, mean-colour baseline " + join_values(m.psnr_baseline, 1));
}

void Trainer::finish(LossWindow& w, int64_t epoch, int64_t last_val_step, int64_t last_ckpt_step) {
  if (w.steps > 0) flush_train_window(w, epoch, learning_rate(opt_.optim, step_ - 1), /*timed=*/false);
  refresh_latent_statistics();
  if (last_val_step != step_ && step_ > summary_.start_step && !data_.val_indices().empty()) {
    ValMetrics m = validate(step_);
    summary_.last_val = m;
    if (metrics_) metrics_->append(m.to_json());
  }
  if (last_ckpt_step != step_) write_checkpoint(step_, epoch);
}

TrainSummary Trainer::run() {
  session_start_ = Clock::now();
  std::unique_ptr<StopSignal> own_stop;
  StopSignal* stop = hooks_.stop;
  if (stop == nullptr) {
    own_stop = std::make_unique<StopSignal>(
        "\nstopping after this step (writing a checkpoint); signal again to quit now\n");
    stop = own_stop.get();
  }
  start_or_resume();
  summary_.preset = opt_.preset;
  summary_.start_step = step_;
  summary_.parameters = count_parameters(*model_);

  LoaderOptions lo;
  lo.batch = opt_.batch;
  lo.world_size = dp_.world_size();
  lo.rank = dp_.rank();
  lo.seed = opt_.seed;
  lo.start_step = step_;
  lo.threads = opt_.data.loader_threads;
  lo.prefetch = opt_.data.prefetch_batches;
  BatchLoader loader(data_.source(), data_.train_indices(), lo);
  const int64_t stop_step = total_steps(loader);
  const double limit_s = opt_.schedule.minutes * 60.0;
  const int64_t global_batch = opt_.batch * dp_.world_size();

  log("episodic train: preset " + opt_.preset + " (" + std::to_string(summary_.parameters) +
      " parameters), recipe " + opt_.recipe + ", " + std::to_string(data_.train_indices().size()) +
      " training / " + std::to_string(data_.val_indices().size()) + " validation clips, batch " +
      std::to_string(opt_.batch) +
      (dp_.world_size() > 1 ? " x " + std::to_string(dp_.world_size()) + " ranks (" + dp_.backend() + ")"
                            : "") +
      ", " + std::to_string(loader.steps_per_epoch()) + " steps/epoch, device " + opt_.device);

  std::unique_ptr<Progress> bar;
  if (!hooks_.quiet && dp_.is_main()) {
    bar = std::make_unique<Progress>("train", stop_step, "steps");
    bar->set(step_);
  }
  model_->train();
  LossWindow window;
  int64_t last_val_step = -1, last_ckpt_step = opt_.resume ? step_ : -1, epoch = 0;
  const Clock::time_point loop_start = Clock::now();

  summary_.target_steps = stop_step;
  for (;;) {
    const bool out_of_time = limit_s > 0 && seconds_since(loop_start) >= limit_s;
    bool want_stop = stop->requested() || out_of_time;
    want_stop = dp_.any(want_stop);
    if (want_stop || (stop_step > 0 && step_ >= stop_step)) {
      summary_.interrupted = stop->requested();
      summary_.time_capped = want_stop && !summary_.interrupted && stop_step > 0 && step_ < stop_step;
      if (summary_.time_capped) {
        log("WARNING: the " + format("%g", opt_.schedule.minutes) + "-minute cap stopped training at step " +
            std::to_string(step_) + " of " + std::to_string(stop_step) +
            "; the results are those of a shorter run (the machine was slower than planned)");
        if (metrics_)
          metrics_->append({{"kind", "stop"},
                            {"reason", "minutes"},
                            {"step", step_},
                            {"target_steps", stop_step},
                            {"minutes", opt_.schedule.minutes}});
      }
      break;
    }
    Batch batch = loader.next();
    EPISODIC_CHECK(batch.step == step_, "loader at step " << batch.step << ", trainer at " << step_);
    epoch = batch.epoch;
    const double lr = learning_rate(opt_.optim, step_);
    const torch::Tensor y = neighbours_.empty() ? labels(batch.indices) : pair_with_neighbours(batch);
    const RecipeOutput r = train_step(batch_tensor(batch.rgb, batch.size, data_.source(), device_), y, lr);
    const double loss = r.loss.total.item<double>();
    window.loss += loss;
    window.recon += r.loss.recon.item<double>();
    window.pred += r.loss.pred.item<double>();
    ++window.steps;

    if (step_ % opt_.schedule.log_every == 0) flush_train_window(window, epoch, lr, /*timed=*/true);
    if (bar) {
      std::string status = "loss " + format("%.5f", loss) + "  lr " + format("%.3g", lr) + "  " +
                           format("%.1f", bar->rate() * global_batch) + " clips/s";
      if (limit_s > 0) status += "  left " + format_duration(limit_s - seconds_since(loop_start));
      bar->advance(1, status);
    }
    if (step_ % opt_.schedule.val_every == 0 && !data_.val_indices().empty()) {
      refresh_latent_statistics();
      validate_and_log();
      last_val_step = step_;
    }
    if (step_ % opt_.schedule.checkpoint_every == 0) {
      refresh_latent_statistics();
      write_checkpoint(step_, epoch);
      last_ckpt_step = step_;
    }
    if (hooks_.after_step) hooks_.after_step(step_);
  }

  finish(window, epoch, last_val_step, last_ckpt_step);
  if (bar)
    bar->finish(summary_.interrupted   ? "stopped by signal"
                : summary_.time_capped ? "stopped by the minutes cap"
                                       : "done");
  if (dp_.is_main()) {
    save_checkpoint(run_.model_path(), model_);
    summary_.model = run_.model_path();
    if (summary_.checkpoint.empty())
      if (auto l = run_.latest_checkpoint()) summary_.checkpoint = l->path;
    try {
      save_training_chart(read_metrics(run_.metrics_path()), run_.chart_path());
      summary_.chart = run_.chart_path();
    } catch (const Error& e) {
      log(std::string("no chart drawn: ") + e.what());
    }
  }
  dp_.barrier();
  summary_.final_step = step_;
  summary_.minutes = seconds_since(session_start_) / 60.0;
  return summary_;
}

}  // namespace

json ValMetrics::to_json() const {
  return {{"kind", "val"},
          {"step", step},
          {"clips", clips},
          {"loss", loss},
          {"loss_recon", loss_recon},
          {"loss_pred", loss_pred},
          {"psnr_recon", psnr_recon},
          {"psnr_recon_std", psnr_recon_std},
          {"psnr_pred", psnr_pred},
          {"psnr_pred_std", psnr_pred_std},
          {"psnr_baseline", psnr_baseline},
          {"psnr_baseline_std", psnr_baseline_std}};
}

ModelOptions training_model_options(const TrainOptions& opt) {
  ModelOptions m = preset(opt.preset);
  make_recipe(opt.recipe, opt.optim)->adapt(m);
  if (opt.no_dropout) m.encoder_dropout(0.0).decoder_dropout(0.0).latent_noise(0.0);
  return m;
}

namespace {
// Every rank must hold the same clips (machines with a dataset copy and a
// cache each); the clip order, counts and size, not where they lie.
void check_same_data(const TrainingData& data, DataParallel& dp) {
  if (dp.world_size() == 1) return;
  const json d = data.describe();
  json mine = json::object();
  for (const char* k : {"train_clips", "val_clips", "train_fingerprint", "frames", "height", "width"})
    mine[k] = d.value(k, json());
  std::string main = mine.dump();
  dp.broadcast_bytes(main);
  const json want = json::parse(main);
  if (const std::string k = first_difference(mine, want); !k.empty())
    throw Error("rank " + std::to_string(dp.rank()) + " trains on other clips than rank 0 (" +
                d.value("source", std::string("?")) + "): " + k + " is " + mine[k].dump() + ", rank 0 has " +
                want.value(k, json()).dump() +
                "; every rank needs the same dataset (or a copy of the same cache)");
}

// Every rank: once all have their data, train; a failure of any rank stops
// the others (DataParallel::guard).
TrainSummary train_with(const TrainOptions& opt, const TrainingData& data, const TrainHooks& hooks,
                        DataParallel& dp) {
  TrainSummary s = dp.guard([&] {
    dp.wait_for_all("data", "open their training data (e.g. build a clip cache)");
    check_same_data(data, dp);
    Trainer t(opt, data, hooks, dp);
    return t.run();
  });
  dp.finish();
  return s;
}
}  // namespace

TrainSummary train(const TrainOptions& opt, const TrainingData& data, const TrainHooks& hooks) {
  validate(opt);
  DataParallel dp(opt.distributed, parse_device(opt.device));
  return train_with(opt, data, hooks, dp);
}

TrainSummary train(const TrainOptions& opt, const TrainHooks& hooks) {
  validate(opt);
  if (opt.data.dataset.empty() && opt.data.cache.empty())
    throw Error("no training data: give --data DATASET or --cache CACHE");
  // The rendezvous comes first, so that a rank whose data fail to open (or
  // whose cache build fails) stops the others at once.
  DataParallel dp(opt.distributed, parse_device(opt.device));
  TrainingData data = dp.guard([&] {
    const ModelOptions m = training_model_options(opt);
    return TrainingData::open(opt, static_cast<int>(m.frames_in() + m.frames_out()),
                              static_cast<int>(m.image_size()));
  });
  return train_with(opt, data, hooks, dp);
}

std::string join_values(const std::vector<double>& values, int decimals) {
  std::string s;
  for (double x : values) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", decimals, x);
    s += (s.empty() ? "" : " ") + std::string(buf);
  }
  return s;
}

}  // namespace episodic

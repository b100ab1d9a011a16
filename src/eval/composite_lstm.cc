#include "eval/composite_lstm.h"

#include <algorithm>
#include <numeric>
#include <random>

#include "util/error.h"
#include "util/progress.h"

namespace episodic::eval {

CompositeLstmImpl::CompositeLstmImpl(int64_t feature_dim, const CompositeLstmOptions& opt)
    : feature_dim_(feature_dim), opt_(opt) {
  EPISODIC_CHECK(feature_dim > 0 && opt.hidden() > 0,
                 "feature_dim=" << feature_dim << " hidden=" << opt.hidden());
  using torch::nn::LSTMOptions;
  encoder_ = register_module("encoder",
                             torch::nn::LSTM(LSTMOptions(feature_dim, opt.hidden()).batch_first(true)));
  recon_ = register_module("recon",
                           torch::nn::LSTM(LSTMOptions(feature_dim, opt.hidden()).batch_first(true)));
  future_ = register_module("future",
                            torch::nn::LSTM(LSTMOptions(feature_dim, opt.hidden()).batch_first(true)));
  recon_head_ = register_module("recon_head", torch::nn::Linear(opt.hidden(), feature_dim));
  future_head_ = register_module("future_head", torch::nn::Linear(opt.hidden(), feature_dim));
}

std::pair<torch::Tensor, torch::Tensor> CompositeLstmImpl::encode(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 3 && x.size(2) == feature_dim_, "expected [B, T, ", feature_dim_, "], got ",
              x.sizes());
  auto out = encoder_->forward(x);
  auto state = std::get<1>(out);  // (h [1, B, H], c [1, B, H])
  return {std::get<0>(state)[0], std::get<1>(state)[0]};
}

torch::Tensor CompositeLstmImpl::unroll(torch::nn::LSTM& lstm, torch::nn::Linear& head,
                                        const torch::Tensor& h, const torch::Tensor& c, int64_t steps) {
  // Unconditioned decoder: zero input at every step, state carried over.
  const auto zeros = torch::zeros({h.size(0), steps, feature_dim_}, h.options());
  auto out = lstm->forward(zeros, std::make_tuple(h.unsqueeze(0), c.unsqueeze(0)));
  return head->forward(std::get<0>(out));  // [B, steps, D]
}

std::pair<torch::Tensor, torch::Tensor> CompositeLstmImpl::forward(const torch::Tensor& x) {
  auto [h, c] = encode(x);
  return {unroll(recon_, recon_head_, h, c, x.size(1)),
          unroll(future_, future_head_, h, c, opt_.frames_out())};
}

namespace {
torch::Tensor stack_frames(const FeatureSequences& seqs, const std::vector<size_t>& idx, int64_t first,
                           int64_t count) {
  const int64_t D = seqs[idx[0]].cols;
  torch::Tensor t = torch::empty({static_cast<int64_t>(idx.size()), count, D});
  for (size_t b = 0; b < idx.size(); ++b) {
    const cv::Mat& m = seqs[idx[b]];
    for (int64_t f = 0; f < count; ++f)
      std::memcpy(t[b][f].data_ptr<float>(), m.ptr<float>(static_cast<int>(first + f)), D * sizeof(float));
  }
  return t;
}
}  // namespace

double train_composite_lstm(CompositeLstm& net, const FeatureSequences& train,
                            const CompositeLstmOptions& opt) {
  const int64_t need = opt.frames_in() + opt.frames_out();
  std::vector<size_t> usable;
  for (size_t i = 0; i < train.size(); ++i) {
    if (train[i].rows < need) continue;
    if (train[i].cols != net->feature_dim() || train[i].type() != CV_32F)
      throw Error("composite LSTM: training sequence " + std::to_string(i) + " has " +
                  std::to_string(train[i].cols) + " features per frame, expected " +
                  std::to_string(net->feature_dim()));
    usable.push_back(i);
  }
  if (usable.empty())
    throw Error("composite LSTM: no training sequence has " + std::to_string(need) + " frames (of " +
                std::to_string(train.size()) + ")");
  torch::manual_seed(opt.seed());
  net->to(opt.device());
  net->train();
  torch::optim::Adam adam(net->parameters(), torch::optim::AdamOptions(opt.learning_rate()));
  std::mt19937_64 rng(opt.seed());
  const size_t bs = static_cast<size_t>(std::max<int64_t>(1, opt.batch_size()));
  Progress bar("train composite LSTM", opt.epochs(), "epochs");
  double last = 0;
  for (int64_t e = 0; e < opt.epochs(); ++e) {
    std::vector<size_t> order = usable;
    for (size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng() % i]);
    double sum = 0;
    int64_t batches = 0;
    for (size_t b0 = 0; b0 < order.size(); b0 += bs) {
      std::vector<size_t> idx(order.begin() + b0, order.begin() + std::min(order.size(), b0 + bs));
      auto in = stack_frames(train, idx, 0, opt.frames_in()).to(opt.device());
      auto fut = stack_frames(train, idx, opt.frames_in(), opt.frames_out()).to(opt.device());
      auto [rec, pred] = net->forward(in);
      auto loss = torch::mse_loss(rec, in.flip({1})) + torch::mse_loss(pred, fut);
      adam.zero_grad();
      loss.backward();
      torch::nn::utils::clip_grad_norm_(net->parameters(), 1.0);
      adam.step();
      sum += loss.item<double>();
      ++batches;
    }
    last = sum / std::max<int64_t>(1, batches);
    char status[48];
    std::snprintf(status, sizeof status, "loss %.5f", last);
    bar.advance(1, status);
  }
  bar.finish();
  net->eval();
  return last;
}

cv::Mat lstm_descriptors(CompositeLstm& net, const FeatureSequences& seqs, const CompositeLstmOptions& opt) {
  torch::NoGradGuard no_grad;
  net->eval();
  const int64_t H = opt.hidden();
  cv::Mat out(static_cast<int>(seqs.size()), static_cast<int>(2 * H), CV_32F);
  for (size_t i = 0; i < seqs.size(); ++i) {
    if (seqs[i].rows < opt.frames_in() || seqs[i].cols != net->feature_dim())
      throw Error("composite LSTM: sequence " + std::to_string(i) + " is [" + std::to_string(seqs[i].rows) +
                  ", " + std::to_string(seqs[i].cols) + "], expected at least [" +
                  std::to_string(opt.frames_in()) + ", " + std::to_string(net->feature_dim()) + "]");
  }
  const size_t bs = 256;
  for (size_t b0 = 0; b0 < seqs.size(); b0 += bs) {
    std::vector<size_t> idx(std::min(bs, seqs.size() - b0));
    std::iota(idx.begin(), idx.end(), b0);
    auto [h, c] = net->encode(stack_frames(seqs, idx, 0, opt.frames_in()).to(opt.device()));
    auto hc = torch::cat({h, c}, 1).to(torch::kCPU).contiguous();
    std::memcpy(out.ptr<float>(static_cast<int>(b0)), hc.data_ptr<float>(), hc.numel() * sizeof(float));
  }
  return out;
}

}  // namespace episodic::eval

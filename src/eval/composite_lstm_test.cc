// The composite LSTM baseline learns its two tasks and gives fixed-size,
// reproducible descriptors.
#include <gtest/gtest.h>

#include <random>

#include "eval/composite_lstm.h"
#include "util/error.h"

using namespace episodic::eval;

namespace {
// Sequences of 10 frames of a 1-hot "dot" moving by +1 or −1 per frame in 12 cells.
FeatureSequences moving_dots(int n, uint64_t seed) {
  std::mt19937 rng(static_cast<uint32_t>(seed));
  FeatureSequences out;
  for (int i = 0; i < n; ++i) {
    cv::Mat1f m = cv::Mat1f::zeros(10, 12);
    const int dir = i % 2 ? 1 : -1, start = static_cast<int>(rng() % 12);
    for (int t = 0; t < 10; ++t) m(t, ((start + dir * t) % 12 + 12) % 12) = 1.0f;
    out.push_back(m);
  }
  return out;
}

double loss_of(CompositeLstm& net, const FeatureSequences& seqs) {
  torch::NoGradGuard g;
  double sum = 0;
  for (const auto& s : seqs) {
    auto x = torch::from_blob(const_cast<float*>(s.ptr<float>(0)), {1, 10, 12}).clone();
    auto [rec, pred] = net->forward(x.narrow(1, 0, 5));
    sum += (torch::mse_loss(rec, x.narrow(1, 0, 5).flip({1})) + torch::mse_loss(pred, x.narrow(1, 5, 5)))
               .item<double>();
  }
  return sum / seqs.size();
}
}  // namespace

TEST(CompositeLstm, TrainingLowersTheLossAndDescriptorsAreReproducible) {
  torch::set_num_threads(1);
  const auto train = moving_dots(24, 1);
  CompositeLstmOptions opt;
  opt.hidden(24).epochs(60).batch_size(8).learning_rate(1e-2).seed(3);
  torch::manual_seed(3);
  CompositeLstm net(12, opt);
  const double before = loss_of(net, train);
  const double final_loss = train_composite_lstm(net, train, opt);
  const double after = loss_of(net, train);
  EXPECT_LT(after, 0.6 * before) << "before " << before << " after " << after << " (train " << final_loss
                                 << ")";

  const auto eval = moving_dots(6, 2);
  const cv::Mat d = lstm_descriptors(net, eval, opt);
  EXPECT_EQ(d.rows, 6);
  EXPECT_EQ(d.cols, 48);  // [h ; c]
  torch::manual_seed(3);
  CompositeLstm again(12, opt);
  train_composite_lstm(again, train, opt);
  EXPECT_EQ(cv::norm(lstm_descriptors(again, eval, opt), d, cv::NORM_INF), 0.0);

  FeatureSequences short_seqs = {cv::Mat1f::zeros(4, 12)};
  EXPECT_THROW(train_composite_lstm(net, short_seqs, opt), episodic::Error);
  EXPECT_THROW(lstm_descriptors(net, short_seqs, opt), episodic::Error);
}

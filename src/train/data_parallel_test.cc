#include "train/data_parallel.h"

#include <gtest/gtest.h>

#include <thread>

#include "testing/process.h"

namespace episodic {
namespace {

using testing::free_port;

TEST(DataParallel, WorldOfOneIsTheIdentity) {
  DistributedOptions d;
  DataParallel dp(d, torch::kCPU);
  EXPECT_EQ(dp.backend(), "none");
  torch::nn::Linear lin(2, 2);
  auto before = lin->weight.clone();
  dp.broadcast_parameters(*lin);
  lin(torch::ones({1, 2})).sum().backward();
  auto g = lin->weight.grad().clone();
  dp.average_gradients(*lin);
  EXPECT_TRUE(torch::equal(lin->weight, before));
  EXPECT_TRUE(torch::equal(lin->weight.grad(), g));
  EXPECT_TRUE(dp.any(true));
  EXPECT_FALSE(dp.any(false));
}

// Two ranks (threads of this process, each with its own Gloo group on
// loopback): broadcast makes the weights equal, averaged gradients of the two
// half batches equal the gradient of the whole batch.
TEST(DataParallel, TwoRanksAverageToTheWholeBatchGradient) {
  torch::manual_seed(0);
  const torch::Tensor x = torch::randn({8, 4}), y = torch::randn({8, 3});
  const int port = free_port();
  torch::Tensor w[2], b[2], gw[2], gb[2];
  bool any_result[2];
  torch::Tensor sum_result[2];
  auto rank_main = [&](int r) {
    DistributedOptions d;
    d.world_size = 2;
    d.rank = r;
    d.master_port = port;
    d.timeout_s = 60;
    DataParallel dp(d, torch::kCPU);
    EXPECT_EQ(dp.backend(), "gloo");
    torch::manual_seed(100 + r);  // different initial weights per rank
    torch::nn::Linear lin(4, 3);
    dp.broadcast_parameters(*lin);
    auto xs = x.narrow(0, 4 * r, 4), ys = y.narrow(0, 4 * r, 4);
    torch::mse_loss(lin(xs), ys).backward();
    dp.average_gradients(*lin);
    w[r] = lin->weight.detach().clone();
    b[r] = lin->bias.detach().clone();
    gw[r] = lin->weight.grad().clone();
    gb[r] = lin->bias.grad().clone();
    any_result[r] = dp.any(r == 1);
    sum_result[r] = torch::full({2}, float(r + 1));
    dp.all_reduce_sum(sum_result[r]);
    dp.finish();  // rank 0 keeps the store up until rank 1 is done with it
  };
  std::thread t1(rank_main, 1);
  rank_main(0);
  t1.join();

  EXPECT_TRUE(torch::equal(w[0], w[1]));
  EXPECT_TRUE(torch::equal(b[0], b[1]));
  torch::nn::Linear ref(4, 3);
  {
    torch::NoGradGuard ng;
    ref->weight.copy_(w[0]);
    ref->bias.copy_(b[0]);
  }
  torch::mse_loss(ref(x), y).backward();
  for (int r = 0; r < 2; ++r) {
    EXPECT_TRUE(torch::allclose(gw[r], ref->weight.grad(), 1e-6, 1e-7)) << gw[r] << ref->weight.grad();
    EXPECT_TRUE(torch::allclose(gb[r], ref->bias.grad(), 1e-6, 1e-7));
    EXPECT_TRUE(any_result[r]);
    EXPECT_TRUE(torch::equal(sum_result[r], torch::full({2}, 3.0f)));
  }
}

}  // namespace
}  // namespace episodic

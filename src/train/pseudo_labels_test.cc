// Pseudo-classes: the motion descriptor by hand, k-means on known clusters,
// determinism, errors; and a recipe that trains on them without labels.
#include "train/pseudo_labels.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <set>

#include "model/composite_model.h"
#include "train/recipe.h"
#include "util/error.h"

namespace episodic {
namespace {

TEST(PseudoLabels, DescriptorIsTheUnitLengthStandardisedDifferenceOfAreaAveragedFrames) {
  torch::manual_seed(3);
  const torch::Tensor clips = torch::rand({2, 4, 3, 8, 8});
  const torch::Tensor d = motion_descriptors(clips, 4);
  ASSERT_EQ(d.sizes(), (std::vector<int64_t>{2, 3 * 3 * 4 * 4}));
  // By hand for clip 1: 2×2 means, per frame and channel to the clip's mean
  // exposure, then differences.
  torch::Tensor x = clips[1].reshape({4, 3, 4, 2, 4, 2}).mean({3, 5});  // [T, C, 4, 4]
  const torch::Tensor mu = x.mean({2, 3}, true), sd = (x - mu).pow(2).mean({2, 3}, true).add(1e-6).sqrt();
  x = (x - mu) / sd * sd.mean(0, true) + mu.mean(0, true);
  torch::Tensor want = (x.narrow(0, 1, 3) - x.narrow(0, 0, 3)).flatten();
  want = want / want.norm();
  EXPECT_TRUE(torch::allclose(d[1], want, 1e-5, 1e-6));
  EXPECT_NEAR(d.norm(2, 1)[0].item<double>(), 1.0, 1e-5);
  // A gain change from frame to frame (exposure drift) is not motion.
  torch::Tensor still = torch::rand({1, 1, 3, 8, 8}).expand({1, 4, 3, 8, 8}).clone();
  for (int t = 0; t < 4; ++t) still[0][t].mul_(1.0 - 0.1 * t);
  EXPECT_LT(motion_descriptors(still, 4).abs().max().item<double>(), 1e-3);
  EXPECT_THROW(motion_descriptors(clips, 3), Error);                  // 8 is not a multiple of 3
  EXPECT_THROW(motion_descriptors(clips.narrow(1, 0, 1), 4), Error);  // one frame
}

TEST(PseudoLabels, MutualNeighboursAreTheRowsThatChooseEachOther) {
  // Five pairs of near twins, one row near a twin but not chosen back, one zero row.
  torch::manual_seed(9);
  const torch::Tensor base = torch::randn({5, 12});
  torch::Tensor x = torch::cat({base, base + 0.01 * torch::randn({5, 12})}, 0);  // rows i and i + 5 are twins
  x = torch::cat({x, (base[0] + 0.2 * torch::randn({12})).unsqueeze(0), torch::zeros({1, 12})}, 0);
  const auto nb1 = mutual_neighbours(x, 1);
  ASSERT_EQ(nb1.size(), 12u);
  for (int64_t i = 0; i < 5; ++i) {
    EXPECT_EQ(nb1[i], std::vector<int64_t>{i + 5}) << i;
    EXPECT_EQ(nb1[i + 5], std::vector<int64_t>{i}) << i;
  }
  EXPECT_TRUE(nb1[10].empty());  // its nearest row prefers its own twin
  EXPECT_TRUE(nb1[11].empty());  // a clip without motion
  // With k = 2 the stray row and one of the twins choose each other too,
  // most similar first; the relation is symmetric.
  const auto nb2 = mutual_neighbours(x, 2);
  for (size_t i = 0; i < nb2.size(); ++i)
    for (int64_t j : nb2[i]) {
      const auto& back = nb2[static_cast<size_t>(j)];
      EXPECT_NE(std::find(back.begin(), back.end(), static_cast<int64_t>(i)), back.end()) << i << "," << j;
    }
  EXPECT_FALSE(nb2[10].empty());
  EXPECT_EQ(nb2[0].front(), 5);
  EXPECT_THROW(mutual_neighbours(x, 0), Error);
}

TEST(PseudoLabels, TheLabelFreeRecipeAsksForNeighboursAndNeedsNoLabels) {
  OptimOptions optim;
  EXPECT_TRUE(make_recipe("motion-label", optim)->needs_labels());
  EXPECT_EQ(make_recipe("motion-label", optim)->neighbour_positives(), 0);
  EXPECT_FALSE(make_recipe("motion-neighbours", optim)->needs_labels());
  EXPECT_EQ(make_recipe("motion-neighbours", optim)->neighbour_positives(), kNeighbourPositives);

  // Decoders that read the last frame, scored on raw frames.
  auto r = make_recipe("motion-neighbours", optim);
  ModelOptions o = preset("tiny");
  r->adapt(o);
  EXPECT_EQ(o.decoder_context(), "last-frame");
  EXPECT_EQ(o.encoder_input(), "diff");
  EXPECT_EQ(o.input_norm(), "frame");
  EXPECT_EQ(o.coarse_grid(), 0);
  torch::manual_seed(7);
  CompositeModel m(o);
  const torch::Tensor clips = torch::rand({4, 10, 3, 16, 16});
  const torch::Tensor y = torch::tensor({0, 0, 1, -1}, torch::kLong);
  RecipeOutput out = r->run(m, clips, y);
  EXPECT_TRUE(torch::equal(out.target_future, clips.narrow(1, 5, 5)));  // raw, not standardised
  EXPECT_TRUE(std::isfinite(out.loss.total.item<double>()));
  out.loss.total.backward();
  EXPECT_THROW(r->run(m, clips), Error);  // the pairs' labels are required
}

TEST(PseudoLabels, RetiredRecipesNameTheirReplacement) {
  for (const char* name : {"motion-content", "motion-diff", "fast", "motion-swap"}) {
    try {
      make_recipe(name, OptimOptions{});
      FAIL() << name << " still registered";
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("retired"), std::string::npos) << what;
      EXPECT_NE(what.find("'motion-neighbours'"), std::string::npos) << what;
    }
  }
  EXPECT_THROW(make_recipe("no-such-recipe", OptimOptions{}), Error);
}

}  // namespace
}  // namespace episodic

// The supervised peers of the recipe bench: each learns the training labels
// and gives the evaluation clips descriptors that recall by class.
#include <gtest/gtest.h>

#include "eval/folds.h"
#include "eval/retrieval.h"
#include "eval/supervised_peers.h"
#include "eval/test_clips.h"
#include "util/error.h"

using namespace episodic::eval;

namespace {

double p1(const Method& m, const ClipSet& eval) {
  const std::vector<int> labels = eval.labels();
  RetrievalOptions ro;
  ro.top = 3;
  const auto rows = evaluate_method(m, labels, make_folds(static_cast<int64_t>(labels.size()), {5, 0.8, 1}),
                                    ro);
  return rows[0].precision_first[0].mean;
}

// The same clips with every label replaced by a label drawn at random.
InMemoryClipSet relabelled(const ClipSet& set, int classes, uint64_t seed) {
  InMemoryClipSet out(set.classes());
  uint64_t s = seed;
  for (size_t i = 0; i < set.size(); ++i) {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    out.add(set.id(i), static_cast<int>((s >> 33) % static_cast<uint64_t>(classes)), set.read(i));
  }
  return out;
}

}  // namespace

TEST(SupervisedPeers, LdaLearnsTheTrainingLabels) {
  const auto train = test_clips::moving_squares(6, 12, 32, 1);
  const auto eval = test_clips::moving_squares(6, 8, 32, 2);
  PeerOptions opt;
  const Method m = lda_peer(train, eval, opt);
  const cv::Mat d = m.describe(Fold{}, 0);
  EXPECT_EQ(d.rows, static_cast<int>(eval.size()));
  EXPECT_EQ(d.cols, 5);  // classes − 1
  const double right = p1(m, eval);
  EXPECT_GT(right, 0.9);
  // Fitted on labels that say nothing, the projection recalls far worse.
  const double shuffled = p1(lda_peer(relabelled(train, 6, 7), eval, opt), eval);
  EXPECT_LT(shuffled, right - 0.3);
}

TEST(SupervisedPeers, Cnn3dTrainsWithinItsStepsAndRecallsByClass) {
  const auto train = test_clips::moving_squares(4, 12, 32, 3);
  const auto eval = test_clips::moving_squares(4, 8, 32, 4);
  PeerOptions opt;
  opt.max_steps = 80;
  opt.batch = 16;
  opt.minutes = 30;  // the step cap ends training
  opt.progress = false;
  const PeerRun run = cnn3d_peer(train, eval, opt);
  EXPECT_EQ(run.steps, 80);
  EXPECT_GT(run.train_accuracy, 0.9);
  const cv::Mat d = run.method.describe(Fold{}, 0);
  EXPECT_EQ(d.rows, static_cast<int>(eval.size()));
  EXPECT_EQ(d.cols, 256);
  EXPECT_GT(p1(run.method, eval), 0.8);
}

TEST(SupervisedPeers, OneClassIsAnError) {
  const auto two = test_clips::moving_squares(2, 4, 32, 5);
  InMemoryClipSet one(two.classes());
  for (size_t i = 0; i < two.size(); ++i) one.add(two.id(i), 0, two.read(i));
  PeerOptions opt;
  EXPECT_THROW(lda_peer(one, two, opt), episodic::Error);
  EXPECT_THROW(cnn3d_peer(one, two, opt), episodic::Error);
}

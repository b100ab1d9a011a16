#include "train/batch_loader.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <set>

#include "util/error.h"

namespace episodic {
namespace {

// 2 frames of 2x2: every byte of clip i is i (mod 256), so a batch shows
// which clips it holds.
MemoryClipSource numbered_source(size_t n) {
  MemoryClipSource s(2, 2, 2);
  for (size_t i = 0; i < n; ++i) s.add(std::vector<uint8_t>(s.clip_bytes(), uint8_t(i)));
  return s;
}

std::vector<size_t> iota(size_t n) {
  std::vector<size_t> v(n);
  std::iota(v.begin(), v.end(), size_t{0});
  return v;
}

TEST(BatchLoader, EpochPermutationIsAPermutationAndChangesPerEpoch) {
  auto idx = iota(50);
  auto p0 = epoch_permutation(idx, 3, 0);
  auto p1 = epoch_permutation(idx, 3, 1);
  auto sorted = p0;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(sorted, idx);
  EXPECT_NE(p0, idx);
  EXPECT_NE(p0, p1);
  EXPECT_EQ(p0, epoch_permutation(idx, 3, 0));
  EXPECT_NE(p0, epoch_permutation(idx, 4, 0));
}

TEST(BatchLoader, BatchesCarryTheClipsTheyName) {
  auto src = numbered_source(10);
  LoaderOptions lo;
  lo.batch = 3;
  lo.threads = 3;
  BatchLoader loader(src, iota(10), lo);
  EXPECT_EQ(loader.steps_per_epoch(), 3);
  std::set<size_t> epoch0;
  for (int64_t s = 0; s < 7; ++s) {
    Batch b = loader.next();
    EXPECT_EQ(b.step, s);
    EXPECT_EQ(b.epoch, s / 3);
    ASSERT_EQ(b.indices.size(), 3u);
    EXPECT_EQ(b.indices, batch_indices(iota(10), lo.seed, 3, 1, 0, s));
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(b.rgb[k * src.clip_bytes()], uint8_t(b.indices[k]));
      if (s < 3) epoch0.insert(b.indices[k]);
    }
  }
  EXPECT_EQ(epoch0.size(), 9u);  // 9 distinct clips in epoch 0, one dropped
}

TEST(BatchLoader, StartingMidwayYieldsTheSameBatches) {
  auto src = numbered_source(23);
  LoaderOptions lo;
  lo.batch = 4;
  lo.seed = 11;
  std::vector<std::vector<size_t>> straight;
  {
    BatchLoader a(src, iota(23), lo);
    for (int s = 0; s < 12; ++s) straight.push_back(a.next().indices);
  }
  lo.start_step = 7;
  BatchLoader b(src, iota(23), lo);
  for (int s = 7; s < 12; ++s) EXPECT_EQ(b.next().indices, straight[s]) << "step " << s;
}

TEST(BatchLoader, RankSlicesMakeUpTheSingleProcessBatch) {
  auto src = numbered_source(30);
  LoaderOptions one;
  one.batch = 6;
  LoaderOptions r0 = one, r1 = one;
  r0.batch = r1.batch = 3;
  r0.world_size = r1.world_size = 2;
  r1.rank = 1;
  BatchLoader a(src, iota(30), one), b0(src, iota(30), r0), b1(src, iota(30), r1);
  for (int s = 0; s < 9; ++s) {
    auto whole = a.next().indices;
    auto x = b0.next().indices, y = b1.next().indices;
    x.insert(x.end(), y.begin(), y.end());
    EXPECT_EQ(x, whole) << "step " << s;
  }
}

class FailingSource : public MemoryClipSource {
 public:
  FailingSource() : MemoryClipSource(1, 1, 1) {
    for (int i = 0; i < 8; ++i) add(std::vector<uint8_t>(3, 0));
  }
  void read_into(size_t i, uint8_t* dst) const override {
    if (i == 5) throw Error("clip 5 is damaged");
    MemoryClipSource::read_into(i, dst);
  }
};

TEST(BatchLoader, ReadErrorsReachTheConsumer) {
  FailingSource src;
  LoaderOptions lo;
  lo.batch = 8;  // every batch holds clip 5
  BatchLoader loader(src, iota(8), lo);
  EXPECT_THROW(loader.next(), Error);
}

TEST(BatchLoader, TooFewClipsForOneBatchIsAnError) {
  auto src = numbered_source(5);
  LoaderOptions lo;
  lo.batch = 3;
  lo.world_size = 2;
  EXPECT_THROW(BatchLoader(src, iota(5), lo), Error);
}

}  // namespace
}  // namespace episodic

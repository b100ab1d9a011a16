#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>

#include "data/clip_cache.h"
#include "data/clip_list.h"
#include "data/preview.h"
#include "data/synth.h"
#include "testing/clips.h"
#include "util/error.h"
#include "util/file_util.h"

namespace fs = std::filesystem;
using namespace episodic;
using episodic::testing::temp_dir;

namespace {

SynthClip render(int cls, uint64_t seed, const std::string& split = "train") {
  SynthClipSpec s;
  s.class_index = cls;
  s.seed = seed;
  s.split = split;
  s.width = s.height = 64;
  return render_synth_clip(s);
}

}  // namespace

TEST(Synth, TwelveClassesNamedLike20bn) {
  const auto& k = synth_classes();
  ASSERT_EQ(k.size(), 12u);
  std::set<std::string> names;
  for (const auto& c : k) {
    names.insert(c.name);
    EXPECT_EQ(c.name.find('['), std::string::npos);
    EXPECT_NE(c.template_text.find("[something]"), std::string::npos);
  }
  EXPECT_EQ(names.size(), 12u);
  EXPECT_EQ(k[0].name, "Pushing something from left to right");
}

TEST(Synth, DeterministicForASeedAndDifferentAcrossSeeds) {
  SynthClip a = render(3, 77), b = render(3, 77), c = render(3, 78);
  EXPECT_EQ(a.video.rgb, b.video.rgb);
  EXPECT_EQ(a.objects[0][5].cx, b.objects[0][5].cx);
  EXPECT_NE(a.video.rgb, c.video.rgb);
  EXPECT_GE(a.video.frames, 24);
  EXPECT_LE(a.video.frames, 48);
}

TEST(Synth, GroundTruthFollowsEachClassMotion) {
  for (uint64_t seed = 1; seed <= 6; ++seed) {
    auto first = [](const SynthClip& s, int o = 0) { return s.objects[o].front(); };
    auto last = [](const SynthClip& s, int o = 0) { return s.objects[o].back(); };
    const double W = 64;
    SynthClip s = render(0, seed);
    EXPECT_GT(last(s).cx - first(s).cx, 0.3 * W) << "left to right, seed " << seed;
    s = render(1, seed);
    EXPECT_LT(last(s).cx - first(s).cx, -0.3 * W);
    s = render(2, seed);
    EXPECT_LT(last(s).cy - first(s).cy, -0.3 * W) << "up is -y";
    s = render(3, seed);
    EXPECT_GT(last(s).cy - first(s).cy, 0.3 * W);
    s = render(4, seed);
    EXPECT_GT(last(s).scale, 2.0 * first(s).scale);
    s = render(5, seed);
    EXPECT_LT(last(s).scale, 0.5 * first(s).scale);
    s = render(6, seed);
    EXPECT_GT(last(s).angle_deg - first(s).angle_deg, 100);
    s = render(7, seed);
    EXPECT_LT(last(s).angle_deg - first(s).angle_deg, -100);
    s = render(8, seed);
    ASSERT_EQ(s.objects.size(), 2u);
    EXPECT_LT(std::abs(last(s, 0).cx - last(s, 1).cx), 0.5 * std::abs(first(s, 0).cx - first(s, 1).cx));
    s = render(9, seed);
    EXPECT_GT(std::abs(last(s, 0).cx - last(s, 1).cx), 2.0 * std::abs(first(s, 0).cx - first(s, 1).cx));
    s = render(10, seed);  // shaking: the horizontal direction changes at least 3 times
    int turns = 0, last_sign = 0;
    for (size_t t = 1; t < s.objects[0].size(); ++t) {
      const double d = s.objects[0][t].cx - s.objects[0][t - 1].cx;
      if (std::abs(d) < 0.3) continue;
      const int sign = d > 0 ? 1 : -1;
      if (last_sign != 0 && sign != last_sign) ++turns;
      last_sign = sign;
    }
    EXPECT_GE(turns, 3) << "seed " << seed;
    s = render(11, seed);  // circle: ends near where it began, after going far from it
    double far = 0;
    for (const auto& t : s.objects[0]) far = std::max<double>(far, std::hypot(t.cx - first(s).cx, t.cy - first(s).cy));
    EXPECT_GT(far, 0.3 * W);
    EXPECT_LT(std::hypot(last(s).cx - first(s).cx, last(s).cy - first(s).cy), 0.12 * W);
  }
}

TEST(Synth, TruthBoxesHoldTheObjectPixels) {
  SynthClip s = render(0, 5);
  for (const auto& t : s.objects[0]) {
    EXPECT_LE(t.box.x0, t.cx);
    EXPECT_GE(t.box.x1, t.cx);
    EXPECT_LE(t.box.y0, t.cy);
    EXPECT_GE(t.box.y1, t.cy);
    EXPECT_GT(t.box.x1 - t.box.x0, 3);
  }
}

TEST(Synth, ValidationAppearanceFamiliesAreDisjointFromTraining) {
  std::set<std::string> train_words, val_words;
  auto words = [](const std::string& s, std::set<std::string>& out) {
    size_t a = 0;
    for (size_t b; (b = s.find(' ', a)) != std::string::npos; a = b + 1) out.insert(s.substr(a, b - a));
    out.insert(s.substr(a));
  };
  for (int cls = 0; cls < 12; ++cls)
    for (uint64_t seed = 0; seed < 8; ++seed) {
      for (const auto& p : render(cls, seed, "train").placeholders) words(p, train_words);
      for (const auto& p : render(cls, seed, "validation").placeholders) words(p, val_words);
    }
  for (const auto& w : val_words) EXPECT_FALSE(train_words.count(w)) << "'" << w << "' in both splits";
  EXPECT_GE(train_words.size(), 8u);
  EXPECT_GE(val_words.size(), 8u);
}

TEST(Synth, DatasetLoadsAs20bnV2BalancedAndCachesExactly) {
  fs::path dir = temp_dir("synth_ds");
  SynthDatasetOptions o;
  o.out = dir / "synth";
  o.per_class = 2;
  o.val_per_class = 1;
  o.width = o.height = 32;
  o.min_frames = 12;
  o.max_frames = 14;
  o.threads = 2;
  auto sum = write_synth_dataset(o);
  EXPECT_EQ(sum.train, 24);
  EXPECT_EQ(sum.validation, 12);
  EXPECT_FALSE(sum.up_to_date);
  EXPECT_TRUE(fs::exists(o.out / "20bn-something-something-v2" / "1.webm"));
  EXPECT_TRUE(write_synth_dataset(o).up_to_date);  // re-run: no-op

  SynthDatasetOptions other = o;
  other.seed = 9;
  EXPECT_THROW(write_synth_dataset(other), Error);

  DatasetOptions d;
  d.probe_sources = true;
  d.min_frames = 10;
  d.threads = 2;
  ClipList l = load_dataset(o.out, d);
  EXPECT_EQ(l.format, "20bn-v2");
  EXPECT_TRUE(l.unusable.empty());
  ASSERT_EQ(l.classes.size(), 12u);
  for (size_t k = 0; k < 12; ++k) EXPECT_EQ(l.classes[k], synth_classes()[k].name);
  std::map<int, int> train, val;
  for (const auto& c : l.clips) ++(c.split == "train" ? train : val)[c.label_index];
  for (int k = 0; k < 12; ++k) {
    EXPECT_EQ(train[k], 2) << k;
    EXPECT_EQ(val[k], 1) << k;
  }

  CacheOptions co;
  co.frames = 10;
  co.height = co.width = 32;
  co.threads = 2;
  EXPECT_EQ(build_cache(l, dir / "cache", co), 36);
  ClipCache cache = ClipCache::open(dir / "cache");
  SampleOptions so;
  so.frames = 10, so.height = so.width = 32;
  for (size_t i = 0; i < cache.size(); i += 7) EXPECT_EQ(cache.read(i).rgb, read_clip(cache.info(i).source, so).rgb);

  PreviewOptions po;
  po.frames = 4;
  po.thumb = 32;
  EXPECT_EQ(write_preview(l, dir / "sheet.png", po), 24);  // 2 per class
  EXPECT_GT(fs::file_size(dir / "sheet.png"), 1000u);
}

TEST(Synth, BadOptionsAreErrors) {
  SynthClipSpec s;
  s.class_index = 12;
  EXPECT_THROW(render_synth_clip(s), Error);
  s.class_index = 0;
  s.width = 8;
  EXPECT_THROW(render_synth_clip(s), Error);
  s.width = 32;
  s.split = "test";
  EXPECT_THROW(render_synth_clip(s), Error);
  SynthDatasetOptions o;
  o.out = temp_dir("synth_bad") / "out";
  o.min_frames = 20;
  o.max_frames = 10;
  EXPECT_THROW(write_synth_dataset(o), Error);
  EXPECT_FALSE(fs::exists(o.out));
}

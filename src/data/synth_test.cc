#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <cstring>
#include <opencv2/imgproc.hpp>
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
    for (const auto& t : s.objects[0])
      far = std::max<double>(far, std::hypot(t.cx - first(s).cx, t.cy - first(s).cy));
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
  for (size_t i = 0; i < cache.size(); i += 7)
    EXPECT_EQ(cache.read(i).rgb, read_clip(cache.info(i).source, so).rgb);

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
  s.split = "testing";
  EXPECT_THROW(render_synth_clip(s), Error);
  s.split = "train";
  s.nuisances.noise = -1;
  EXPECT_THROW(render_synth_clip(s), Error);
  s.nuisances.noise = 0;
  s.nuisances.shake = 0.5;
  EXPECT_THROW(render_synth_clip(s), Error);
  SynthDatasetOptions o;
  o.out = temp_dir("synth_bad") / "out";
  o.min_frames = 20;
  o.max_frames = 10;
  EXPECT_THROW(write_synth_dataset(o), Error);
  EXPECT_FALSE(fs::exists(o.out));
}

// ---------------------------------------------------------------- realistic mode

namespace {

SynthClip render_n(int cls, uint64_t seed, const SynthNuisances& n, const std::string& split = "train",
                   int w = 80, int h = 60) {
  SynthClipSpec s;
  s.class_index = cls;
  s.seed = seed;
  s.split = split;
  s.width = w;
  s.height = h;
  s.min_frames = s.max_frames = 24;
  s.nuisances = n;
  return render_synth_clip(s);
}

// Mean absolute difference of two clips' pixels.
double mad(const Clip& a, const Clip& b) {
  double s = 0;
  for (size_t i = 0; i < a.rgb.size(); ++i) s += std::abs(int(a.rgb[i]) - int(b.rgb[i]));
  return s / static_cast<double>(a.rgb.size());
}

double frame_mean(const Clip& c, int t) {
  const uint8_t* p = c.frame(t);
  double s = 0;
  for (size_t i = 0; i < c.frame_bytes(); ++i) s += p[i];
  return s / static_cast<double>(c.frame_bytes());
}

// Mean absolute difference between frames t and u.
double frame_mad(const Clip& c, int t, int u) {
  double s = 0;
  for (size_t i = 0; i < c.frame_bytes(); ++i) s += std::abs(int(c.frame(t)[i]) - int(c.frame(u)[i]));
  return s / static_cast<double>(c.frame_bytes());
}

cv::Mat grey(const Clip& c, int t) {
  cv::Mat rgb(c.height, c.width, CV_8UC3, const_cast<uint8_t*>(c.frame(t))), g, f;
  cv::cvtColor(rgb, g, cv::COLOR_RGB2GRAY);
  g.convertTo(f, CV_64F);
  return f;
}

SynthNuisances only_photos() {
  SynthNuisances n;
  n.photos = true;
  return n;
}

}  // namespace

TEST(SynthRealistic, DeterministicForASeedAndDifferentAcrossSeeds) {
  const SynthNuisances n = realistic_nuisances();
  SynthClip a = render_n(0, 5, n), b = render_n(0, 5, n), c = render_n(0, 6, n);
  EXPECT_EQ(a.video.rgb, b.video.rgb);
  EXPECT_EQ(a.objects[0][7].cx, b.objects[0][7].cx);
  EXPECT_EQ(a.hand_visible, b.hand_visible);
  EXPECT_NE(a.video.rgb, c.video.rgb);
  // All nuisances off is the clean clip, pixel for pixel.
  SynthClip clean = render_n(0, 5, {}), off = render_n(0, 5, SynthNuisances{});
  EXPECT_EQ(clean.video.rgb, off.video.rgb);
  EXPECT_NE(clean.video.rgb, a.video.rgb);
}

TEST(SynthRealistic, PhotoSetsAndObjectFamiliesAreDisjointAcrossTheThreeSplits) {
  std::set<std::string> seen;
  for (const char* split : {"train", "validation", "test"})
    for (const auto& f : synth_photo_set(split)) {
      EXPECT_TRUE(seen.insert(f).second) << f << " in two photo sets";
      EXPECT_TRUE(fs::exists(synth_photo_dir() / f)) << f;
    }
  EXPECT_THROW(synth_photo_set("other"), Error);
  // Placeholders name the object's photograph and shape: no word shared
  // between the splits except the colour names.
  std::map<std::string, std::set<std::string>> words;
  const std::set<std::string> hues = {"red",  "orange", "yellow", "lime",   "green",  "teal",
                                      "cyan", "azure",  "blue",   "violet", "purple", "pink"};
  for (const char* split : {"train", "validation", "test"})
    for (int cls = 0; cls < 12; ++cls)
      for (uint64_t seed = 0; seed < 3; ++seed)
        for (const auto& p : render_n(cls, seed, only_photos(), split, 32, 32).placeholders) {
          size_t a = 0;
          for (size_t b; (b = p.find(' ', a)) != std::string::npos; a = b + 1)
            if (!hues.count(p.substr(a, b - a))) words[split].insert(p.substr(a, b - a));
          words[split].insert(p.substr(a));
        }
  for (const char* x : {"train", "validation", "test"})
    for (const char* y : {"train", "validation", "test"}) {
      if (std::string(x) >= y) continue;
      for (const auto& w : words[x])
        EXPECT_FALSE(words[y].count(w)) << "'" << w << "' in " << x << " and " << y;
    }
  EXPECT_GE(words["test"].size(), 5u);
  // The photographs' textures: a photo background has far more detail than a drawn one.
  const Clip photo = render_n(3, 1, only_photos()).video, drawn = render_n(3, 1, {}).video;
  EXPECT_NE(photo.rgb, drawn.rgb);
}

TEST(SynthRealistic, MissingPhotographsAreAClearError) {
  SynthClipSpec s;
  s.nuisances.photos = true;
  s.photo_dir = temp_dir("synth_no_photos");
  try {
    render_synth_clip(s);
    FAIL() << "no error without photographs";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("mate-backgrounds"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("Blinds.jpg"), std::string::npos) << e.what();
  }
}

TEST(SynthRealistic, LightingDriftsTheExposureWithinAClip) {
  SynthNuisances n;
  n.lighting = 0.4;
  double drift = 0, clean = 0;
  for (uint64_t seed = 0; seed < 6; ++seed) {
    const Clip a = render_n(2, seed, n).video, b = render_n(2, seed, {}).video;
    drift += std::abs(frame_mean(a, 23) - frame_mean(a, 0));
    clean += std::abs(frame_mean(b, 23) - frame_mean(b, 0));
  }
  EXPECT_GT(drift / 6, 5.0);
  EXPECT_GT(drift, 4 * clean);
}

TEST(SynthRealistic, NoiseHasTheAskedSpread) {
  SynthNuisances n;
  n.noise = 10;
  const Clip a = render_n(1, 3, n).video;
  // Neighbouring-frame differences of a static region (the top-left corner,
  // where no moving object passes) are noise alone.
  double sq = 0;
  int count = 0;
  for (int t = 1; t < a.frames; ++t)
    for (int y = 0; y < 6; ++y)
      for (int x = 0; x < 6; ++x)
        for (int c = 0; c < 3; ++c) {
          const double d = double(a.frame(t)[(y * a.width + x) * 3 + c]) -
                           a.frame(t - 1)[(y * a.width + x) * 3 + c];
          sq += d * d, ++count;
        }
  const double sd_per_frame = std::sqrt(sq / count /
                                        2);  // the difference of two frames has twice the variance
  EXPECT_GT(sd_per_frame, 0.6 * 10);
  EXPECT_LT(sd_per_frame, 1.5 * 10);
}

TEST(SynthRealistic, ShakeAndPanMoveTheWholeView) {
  SynthNuisances pan;
  pan.pan = 0.3;
  SynthNuisances shake;
  shake.shake = 0.05;
  double moved = 0, still = 0, jitter = 0;
  for (uint64_t seed = 0; seed < 4; ++seed) {
    const Clip p = render_n(6, seed, pan, "train", 96, 96).video;  // turning: the object stays in place
    const Clip c = render_n(6, seed, {}, "train", 96, 96).video;
    const Clip s = render_n(6, seed, shake, "train", 96, 96).video;
    moved += cv::norm(cv::phaseCorrelate(grey(p, 0), grey(p, p.frames - 1)));
    still += cv::norm(cv::phaseCorrelate(grey(c, 0), grey(c, c.frames - 1)));
    for (int t = 1; t < s.frames; ++t) jitter += frame_mad(s, t, t - 1) - frame_mad(c, t, t - 1);
  }
  EXPECT_GT(moved / 4, 0.3 * 0.5 * 96 * 0.6) << "a pan of 15-30 % of the width";
  EXPECT_GT(moved, 3 * still);
  EXPECT_GT(jitter, 0.0);
}

TEST(SynthRealistic, HandOccludesAndClutterAddsStaticObjects) {
  SynthNuisances n;
  n.hand = 1;
  n.clutter = 4;
  int max_clutter = 0;
  for (uint64_t seed = 0; seed < 8; ++seed) {
    const SynthClip s = render_n(0, seed, n);
    EXPECT_TRUE(s.has_hand);
    int visible = 0;
    for (bool v : s.hand_visible) visible += v;
    EXPECT_GT(visible, 0) << seed;
    EXPECT_GE(s.distractors.size(), 1u);
    EXPECT_LE(s.distractors.size(), 4u);
    max_clutter = std::max(max_clutter, static_cast<int>(s.distractors.size()));
    // The arm changes pixels of the frames it is in.
    SynthNuisances no_hand = n;
    no_hand.hand = 0;
    const SynthClip c = render_n(0, seed, no_hand);
    EXPECT_EQ(c.distractors.size(), s.distractors.size());
    for (int t = 0; t < s.video.frames; ++t)
      if (s.hand_visible[t])
        EXPECT_NE(std::memcmp(s.video.frame(t), c.video.frame(t), s.video.frame_bytes()), 0)
            << seed << " " << t;
  }
  EXPECT_GE(max_clutter, 3);
  n.hand = 0;
  for (uint64_t seed = 0; seed < 4; ++seed) EXPECT_FALSE(render_n(0, seed, n).has_hand);
}

TEST(SynthRealistic, NonSquareFramesKeepTheTruthInTheFrame) {
  const SynthClip s = render_n(0, 2, realistic_nuisances(), "validation", 160, 120);
  EXPECT_EQ(s.video.width, 160);
  EXPECT_EQ(s.video.height, 120);
  EXPECT_GT(s.objects[0].back().cx - s.objects[0].front().cx, 0.25 * 160);
  for (const auto& t : s.objects[0]) {
    EXPECT_GE(t.cx, 0);
    EXPECT_LE(t.cx, 160);
    EXPECT_GE(t.cy, 0);
    EXPECT_LE(t.cy, 120);
  }
}

TEST(SynthRealistic, HeldOutDatasetSharesTrainingAndNotValidation) {
  fs::path dir = temp_dir("synth_real");
  SynthDatasetOptions o;
  o.out = dir / "tune";
  o.per_class = 1;
  o.val_per_class = 1;
  o.width = 48;
  o.height = 36;
  o.min_frames = o.max_frames = 12;
  o.threads = 2;
  o.nuisances = realistic_nuisances();
  write_synth_dataset(o);
  SynthDatasetOptions h = o;
  h.out = dir / "report";
  h.validation_families = "test";
  write_synth_dataset(h);
  DatasetOptions d;
  d.threads = 2;
  ClipList a = load_dataset(o.out, d), b = load_dataset(h.out, d);
  ASSERT_EQ(a.clips.size(), b.clips.size());
  SampleOptions so;
  so.frames = 4, so.height = 36, so.width = 48;
  for (size_t i = 0; i < a.clips.size(); ++i) {
    const bool same = read_clip(a.clips[i].source, so).rgb == read_clip(b.clips[i].source, so).rgb;
    EXPECT_EQ(same, a.clips[i].split == "train") << a.clips[i].id;
  }
  const std::string meta = read_file(h.out / "episodic-synth.json");
  EXPECT_NE(meta.find("\"validation_families\":\"test\""), std::string::npos);
  EXPECT_NE(meta.find("mate-backgrounds"), std::string::npos);
  SynthDatasetOptions bad = o;
  bad.out = dir / "bad";
  bad.validation_families = "train";
  EXPECT_THROW(write_synth_dataset(bad), Error);
}

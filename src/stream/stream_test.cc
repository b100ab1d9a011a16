// The stream component without a model: the ring buffer, file and folder
// sources (frames, times, the same bytes read_clip gives), the cutters on
// known boundaries, boundary scores, and the long synthetic videos.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include "data/synth.h"
#include "data/synth_long.h"
#include "stream/bounded_queue.h"
#include "stream/cutters.h"
#include "stream/frame_source.h"
#include "stream/watch_score.h"
#include "testing/temp_dir.h"
#include "util/error.h"
#include "video/frame_sequence.h"
#include "video/video_writer.h"

namespace episodic {
namespace {
namespace fs = std::filesystem;

using Tmp = testing::TempDir;

Clip synth_video(int frames, int seed) {
  SynthClipSpec s;
  s.seed = static_cast<uint64_t>(seed);
  s.width = s.height = 48;
  s.min_frames = s.max_frames = frames;
  return render_synth_clip(s).video;
}

std::vector<StreamFrame> read_all(FrameSource& src) {
  std::vector<StreamFrame> out;
  StreamFrame f;
  for (;;) {
    const auto r = src.next(f, 1.0);
    if (r == FrameSource::Next::kEnd) break;
    if (r == FrameSource::Next::kFrame) out.push_back(f);
  }
  return out;
}

TEST(BoundedQueue, DropsTheOldestWhenFullAndCounts) {
  BoundedQueue<int> q(4, Overflow::kDropOldest);
  for (int i = 0; i < 10; ++i) EXPECT_TRUE(q.push(i));
  EXPECT_EQ(q.dropped(), 6);
  EXPECT_EQ(q.size(), 4u);
  q.close();
  int x = -1;
  for (int want = 6; want < 10; ++want) {
    ASSERT_EQ(q.pop(x, 0.1), PopResult::kItem);
    EXPECT_EQ(x, want);
  }
  EXPECT_EQ(q.pop(x, 0.1), PopResult::kClosed);
  EXPECT_FALSE(q.push(11));
}

TEST(BoundedQueue, BlockingQueueLosesNothingAndStaysBounded) {
  BoundedQueue<int> q(2, Overflow::kBlock);
  std::thread producer([&] {
    for (int i = 0; i < 200; ++i) q.push(i);
    q.close();
  });
  int x = 0, want = 0;
  while (q.pop(x, 5.0) == PopResult::kItem) {
    EXPECT_LE(q.size(), 2u);
    EXPECT_EQ(x, want++);
  }
  producer.join();
  EXPECT_EQ(want, 200);
  EXPECT_EQ(q.dropped(), 0);
  EXPECT_EQ(q.pop(x, 0.01), PopResult::kClosed);
}

TEST(FrameSource, FileFramesTimesAndBytesMatchReadClip) {
  Tmp tmp;
  const fs::path file = tmp.path / "v.webm";
  VideoWriteOptions w;
  w.fps = 12;
  write_video(file, synth_video(30, 3), w);
  EXPECT_EQ(FrameSource::classify(file.string()), SourceKind::kFile);
  StreamOptions so;
  so.width = so.height = 32;
  FrameSource src(file.string(), so);
  EXPECT_FALSE(src.live());
  EXPECT_EQ(src.name(), fs::absolute(file).lexically_normal().string());
  const auto frames = read_all(src);
  ASSERT_EQ(frames.size(), 30u);
  for (size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ(frames[i].index, static_cast<int64_t>(i));
    EXPECT_NEAR(frames[i].t, i / 12.0, 1e-3);
  }
  EXPECT_EQ(src.stats().received, 30);
  EXPECT_EQ(src.stats().dropped, 0);
  EXPECT_TRUE(src.error().empty());
  // A segment sampled from the stream's frames is what read_clip samples.
  SampleOptions s;
  s.frames = 6;
  s.width = s.height = 32;
  s.start_s = 0.5;
  s.end_s = 2.0;
  const Clip want = read_clip(file, s);
  std::vector<const StreamFrame*> in;
  for (const auto& f : frames)
    if (f.t >= 0.5 - 1e-6 && f.t < 2.0 - 1e-6) in.push_back(&f);
  const auto idx = sample_frame_indices(static_cast<int>(in.size()), 6);
  for (int t = 0; t < 6; ++t) {
    EXPECT_EQ(in[idx[t]]->index, want.source_frame_index[t]);
    EXPECT_TRUE(std::equal(in[idx[t]]->rgb.begin(), in[idx[t]]->rgb.end(), want.frame(t))) << "frame " << t;
  }
  // Resuming skips the frames before the resume point.
  so.skip_until_s = 1.0;
  FrameSource again(file.string(), so);
  const auto rest = read_all(again);
  ASSERT_EQ(rest.size(), 18u);
  EXPECT_EQ(rest.front().index, 12);
}

TEST(FrameSource, FolderAtItsFrameRate) {
  Tmp tmp;
  const Clip c = synth_video(8, 4);
  for (int t = 0; t < c.frames; ++t) {
    cv::Mat rgb(c.height, c.width, CV_8UC3, const_cast<uint8_t*>(c.frame(t))), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    cv::imwrite((tmp.path / ("f" + std::to_string(t) + ".png")).string(), bgr);
  }
  StreamOptions so;
  so.width = so.height = 48;
  so.folder_fps = 4;
  FrameSource src(tmp.path.string(), so);
  EXPECT_EQ(src.kind(), SourceKind::kFolder);
  const auto frames = read_all(src);
  ASSERT_EQ(frames.size(), 8u);
  EXPECT_DOUBLE_EQ(frames[5].t, 1.25);
  EXPECT_TRUE(std::equal(frames[5].rgb.begin(), frames[5].rgb.end(), c.frame(5)));
}

TEST(FrameSource, ClassifiesAndRefusesWithTheSourceNamed) {
  EXPECT_EQ(FrameSource::classify("/dev/video3"), SourceKind::kCamera);
  EXPECT_EQ(FrameSource::classify("0"), SourceKind::kCamera);
  EXPECT_EQ(FrameSource::classify("rtsp://10.0.0.2/cam"), SourceKind::kStream);
  StreamOptions so;
  try {
    FrameSource src("/no/such/video.webm", so);
    FAIL() << "opened a missing file";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/no/such/video.webm"), std::string::npos) << e.what();
  }
  Tmp tmp;
  std::ofstream(tmp.path / "junk.mp4") << "not a video";
  EXPECT_THROW(FrameSource((tmp.path / "junk.mp4").string(), so), Error);
}

TEST(WindowCutter, WindowsEveryStrideOnceComplete) {
  WindowCutter w(2.0, 1.0);
  EXPECT_TRUE(w.advance(1.9).empty());
  auto a = w.advance(2.0);
  ASSERT_EQ(a.size(), 1u);
  EXPECT_DOUBLE_EQ(a[0].start_s, 0);
  EXPECT_DOUBLE_EQ(a[0].end_s, 2);
  auto b = w.advance(4.5);
  ASSERT_EQ(b.size(), 2u);
  EXPECT_DOUBLE_EQ(b[1].start_s, 2);
  EXPECT_DOUBLE_EQ(w.next_start(), 3);
  EXPECT_THROW(WindowCutter(0, 1), Error);
}

// A noisy flat surprise with peaks at known times.
std::vector<std::pair<double, double>> signal(const std::vector<std::pair<double, double>>& peaks,
                                              double end) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> noise(0.009, 0.011);
  std::vector<std::pair<double, double>> s;
  for (int k = 0; k * 0.25 < end; ++k) {
    const double t = k * 0.25;
    double e = noise(rng);
    for (const auto& [pt, h] : peaks)
      if (std::fabs(t - pt) < 1e-9) e = h;
      else if (std::fabs(t - pt) < 0.3) e = std::max(e, h / 2);  // a shoulder beside each peak
    s.emplace_back(t, e);
  }
  return s;
}

std::vector<Segment> run(SurpriseCutter& c, const std::vector<std::pair<double, double>>& s, double end) {
  std::vector<Segment> out;
  for (const auto& [t, e] : s)
    for (const auto& seg : c.push(t, e)) out.push_back(seg);
  for (const auto& seg : c.finish(end)) out.push_back(seg);
  return out;
}

TEST(SurpriseCutter, CutsAtThePeaksAndClosesTheLastEpisode) {
  SurpriseOptions o;
  SurpriseCutter c(o, 0.0);
  const auto segs = run(c, signal({{3.0, 0.05}, {7.5, 0.04}, {11.0, 0.06}}, 14.0), 14.0);
  ASSERT_EQ(c.cuts().size(), 3u);
  EXPECT_DOUBLE_EQ(c.cuts()[0], 3.0);
  EXPECT_DOUBLE_EQ(c.cuts()[1], 7.5);
  EXPECT_DOUBLE_EQ(c.cuts()[2], 11.0);
  ASSERT_EQ(segs.size(), 4u);
  EXPECT_DOUBLE_EQ(segs[0].start_s, 0);
  EXPECT_DOUBLE_EQ(segs[3].end_s, 14.0);
  for (size_t i = 1; i < segs.size(); ++i) EXPECT_DOUBLE_EQ(segs[i].start_s, segs[i - 1].end_s);
}

TEST(SurpriseCutter, MinimumLengthMergeAndMaximumLength) {
  SurpriseOptions o;
  o.min_episode_s = 2.0;
  o.max_episode_s = 5.0;
  o.merge_s = 0.5;
  SurpriseCutter c(o, 0.0);
  // 4.0 and 4.5 are one cut (the larger wins); 5.5 is too close to it.
  const auto segs = run(c, signal({{4.0, 0.03}, {4.5, 0.05}, {5.5, 0.08}}, 16.0), 16.0);
  ASSERT_GE(c.cuts().size(), 2u);
  EXPECT_DOUBLE_EQ(c.cuts()[0], 4.5);
  for (size_t i = 0; i < segs.size(); ++i) {
    if (i + 1 < segs.size())
      EXPECT_GE(segs[i].end_s - segs[i].start_s, o.min_episode_s - 1e-9);  // the last ends with the stream
    EXPECT_LE(segs[i].end_s - segs[i].start_s, o.max_episode_s + 1e-9);
  }
  EXPECT_DOUBLE_EQ(segs.back().end_s, 16.0);
}

TEST(SurpriseCutter, AFlatSignalIsCutOnlyAtTheMaximumLength) {
  SurpriseOptions o;
  o.max_episode_s = 4.0;
  SurpriseCutter c(o, 10.0);
  const auto segs = run(c, signal({}, 20.0), 20.0);
  for (const auto& s : segs) EXPECT_LE(s.end_s - s.start_s, 4.0 + 1e-9);
  EXPECT_GE(segs.size(), 3u);
  EXPECT_DOUBLE_EQ(segs.front().start_s, 10.0);
}

TEST(WatchScore, BoundariesMatchOneToOneWithinTolerance) {
  const auto s = score_boundaries({3.0, 6.0, 9.0}, {2.7, 3.2, 6.6, 8.9, 12.0}, 0.5);
  EXPECT_EQ(s.matched, 2);  // 3.2 → 3.0 (2.7 is left over), 8.9 → 9.0; 6.6 is too far
  EXPECT_DOUBLE_EQ(s.precision, 2.0 / 5);
  EXPECT_DOUBLE_EQ(s.recall, 2.0 / 3);
  EXPECT_NEAR(s.f1, 2 * 0.4 * (2.0 / 3) / (0.4 + 2.0 / 3), 1e-12);
  EXPECT_EQ(score_boundaries({}, {}, 0.5).f1, 0);
}

TEST(SynthLong, VideoAndBoundariesAgree) {
  Tmp tmp;
  SynthLongOptions o;
  o.out = tmp.path;
  o.clips = 3;
  o.width = o.height = 32;
  o.min_frames = 12;
  o.max_frames = 18;
  const auto s = write_synth_long(o);
  ASSERT_EQ(s.videos.size(), 1u);
  const auto clips = read_synth_long_csv(tmp.path / "long-000.csv");
  ASSERT_EQ(clips.size(), 3u);
  EXPECT_EQ(clips[0].start_frame, 0);
  for (size_t i = 1; i < clips.size(); ++i) EXPECT_EQ(clips[i].start_frame, clips[i - 1].end_frame);
  for (const auto& c : clips) {
    EXPECT_EQ(c.label, synth_classes().at(c.class_index).name);
    EXPECT_NEAR(c.start_s, c.start_frame / 12.0, 1e-6);
  }
  ReadFramesOptions ro;
  ro.fit_width = ro.fit_height = 32;
  const Clip all = to_clip(read_all_frames(s.videos[0], ro));
  EXPECT_EQ(all.frames, clips.back().end_frame);
  EXPECT_EQ(load_truth_folder(tmp.path).count("long-000"), 1u);
  std::ofstream(tmp.path / "bad.csv")
      << "clip,class_index,label,start_s,end_s,start_frame,end_frame\nx,1,nolabel\n";
  EXPECT_THROW(read_synth_long_csv(tmp.path / "bad.csv"), Error);
}

}  // namespace
}  // namespace episodic

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "testing/temp_dir.h"
#include "util/error.h"
#include "video/clip.h"
#include "video/frame_sequence.h"
#include "video/media_files.h"
#include "video/video_writer.h"

namespace fs = std::filesystem;
using namespace episodic;

namespace {

using episodic::testing::temp_dir;

// A clip whose frame t is a flat colour that encodes t: R = 8t, G = 250 - 8t, B = 40.
Clip numbered_clip(int frames, int h, int w) {
  Clip c;
  c.frames = frames, c.height = h, c.width = w;
  c.rgb.resize(c.frame_bytes() * frames);
  for (int t = 0; t < frames; ++t) {
    uint8_t* f = c.frame(t);
    for (int i = 0; i < h * w; ++i) {
      f[3 * i + 0] = static_cast<uint8_t>((8 * t) % 256);
      f[3 * i + 1] = static_cast<uint8_t>(250 - (8 * t) % 250);
      f[3 * i + 2] = 40;
    }
  }
  return c;
}

double channel_mean(const Clip& c, int t, int ch) {
  double s = 0;
  const uint8_t* f = c.frame(t);
  for (int i = 0; i < c.height * c.width; ++i) s += f[3 * i + ch];
  return s / (c.height * c.width);
}

// Checks that each sampled frame shows the source frame it claims to be.
void expect_frames_match_indices(const Clip& c, double tol) {
  for (int t = 0; t < c.frames; ++t) {
    int src = c.source_frame_index[t];
    EXPECT_NEAR(channel_mean(c, t, 0), (8 * src) % 256, tol) << "t=" << t << " src=" << src;
    EXPECT_NEAR(channel_mean(c, t, 2), 40, tol) << "t=" << t;
  }
}

std::vector<int> indices_for(int available, int n) { return sample_frame_indices(available, n); }

}  // namespace

TEST(SampleFrameIndices, EquallySpacedFromFirstToLast) {
  EXPECT_EQ(indices_for(10, 10), (std::vector<int>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9}));
  EXPECT_EQ(indices_for(19, 10), (std::vector<int>{0, 2, 4, 6, 8, 10, 12, 14, 16, 18}));
  EXPECT_EQ(indices_for(28, 10), (std::vector<int>{0, 3, 6, 9, 12, 15, 18, 21, 24, 27}));
  // 24 frames, 5 samples: 23 * i / 4 = 0, 5.75, 11.5, 17.25, 23 -> rounded half up.
  EXPECT_EQ(indices_for(24, 5), (std::vector<int>{0, 6, 12, 17, 23}));
  EXPECT_EQ(indices_for(7, 1), (std::vector<int>{3}));
  EXPECT_THROW(indices_for(4, 5), Error);
}

TEST(ReadClip, EveryContainerDecodesAndSamplesTheRightFrames) {
  fs::path dir = temp_dir("containers");
  Clip src = numbered_clip(30, 48, 64);
  for (const char* ext : {".webm", ".mp4", ".avi", ".mkv", ".mov"}) {
    fs::path p = dir / (std::string("clip") + ext);
    VideoWriteOptions wo;
    wo.crf = 10;
    write_video(p, src, wo);
    ASSERT_TRUE(looks_like_clip(p)) << p;
    SampleOptions o;
    o.frames = 10, o.height = 24, o.width = 32;
    Clip c = read_clip(p, o);
    EXPECT_EQ(c.frames, 10);
    EXPECT_EQ(c.height, 24);
    EXPECT_EQ(c.width, 32);
    ASSERT_EQ(c.rgb.size(), 10u * 24 * 32 * 3);
    EXPECT_EQ(c.source_frame_index, indices_for(30, 10)) << ext;
    expect_frames_match_indices(c, 8.0);
    EXPECT_EQ(read_clips(p, {o})[0].passes, 1) << ext;  // decoded once
  }
}

TEST(ReadClip, OutputIsRgbAndCentreCropTakesTheMiddleSquare) {
  fs::path dir = temp_dir("crop");
  // 64x32 frames: left quarter red, middle half green, right quarter blue.
  Clip src;
  src.frames = 12, src.height = 32, src.width = 64;
  src.rgb.resize(src.frame_bytes() * 12);
  for (int t = 0; t < 12; ++t)
    for (int y = 0; y < 32; ++y)
      for (int x = 0; x < 64; ++x) {
        uint8_t* px = src.frame(t) + 3 * (y * 64 + x);
        px[0] = x < 16 ? 230 : 10;
        px[1] = (x >= 16 && x < 48) ? 230 : 10;
        px[2] = x >= 48 ? 230 : 10;
      }
  VideoWriteOptions wo;
  wo.crf = 4;
  write_video(dir / "c.mp4", src, wo);
  SampleOptions o;
  o.frames = 3, o.height = 16, o.width = 16;
  Clip whole = read_clip(dir / "c.mp4", o);
  const uint8_t* left = whole.frame(0) + 3 * (8 * 16 + 1);
  EXPECT_GT(left[0], 150);  // red at the left edge, in R of RGB
  EXPECT_LT(left[2], 80);
  o.center_crop = true;
  Clip crop = read_clip(dir / "c.mp4", o);
  for (int x : {1, 8, 14}) {
    const uint8_t* px = crop.frame(1) + 3 * (8 * 16 + x);
    EXPECT_GT(px[1], 150) << "x=" << x;
    EXPECT_LT(px[0], 80) << "x=" << x;
  }
}

TEST(ReadClip, SegmentSamplesInsideItOnly) {
  fs::path dir = temp_dir("segment");
  write_video(dir / "s.webm", numbered_clip(48, 32, 32), {});  // 12 fps, 4 s
  SampleOptions o;
  o.frames = 5, o.height = o.width = 16;
  o.start_s = 1.0, o.end_s = 3.0;  // frames 12..35 (t = k / 12 s)
  Clip c = read_clip(dir / "s.webm", o);
  std::vector<int> expect;
  for (int k : indices_for(24, 5)) expect.push_back(12 + k);
  EXPECT_EQ(c.source_frame_index, expect);
  expect_frames_match_indices(c, 10.0);

  // Several segments in one pass give what separate calls give.
  SampleOptions o2 = o;
  o2.start_s = 0.5, o2.end_s = 10.0;  // end clamped: frames 6..47
  auto both = read_clips(dir / "s.webm", {o, o2});
  ASSERT_TRUE(both[0].clip && both[1].clip);
  EXPECT_EQ(both[0].clip->source_frame_index, expect);
  std::vector<int> expect2;
  for (int k : indices_for(42, 5)) expect2.push_back(6 + k);
  EXPECT_EQ(both[1].clip->source_frame_index, expect2);
  EXPECT_EQ(both[0].clip->rgb, c.rgb);

  SampleOptions outside = o;
  outside.start_s = 20.0, outside.end_s = 25.0;
  auto r = read_clips(dir / "s.webm", {outside});
  EXPECT_FALSE(r[0].clip);
  EXPECT_NE(r[0].reason.find("has no frames"), std::string::npos) << r[0].reason;
}

TEST(ReadClip, WrongOrMissingFrameCountStillSamplesExactly) {
  // Written to a pipe, Matroska has no duration: the reader gets no usable
  // frame count and must count while decoding. With a small decoding memory
  // the frames exceed the keep-everything budget, which forces the exact
  // second pass for the piped file and the estimate window for the normal one.
  fs::path dir = temp_dir("nocount");
  Clip src = numbered_clip(400, 16, 16);
  std::ofstream(dir / "raw.rgb", std::ios::binary)
      .write(reinterpret_cast<const char*>(src.rgb.data()), src.rgb.size());
  std::string cmd = ffmpeg_binary() +
                    " -nostdin -loglevel error -y -f rawvideo -pix_fmt rgb24 -s 16x16 -r 25 -i '" +
                    (dir / "raw.rgb").string() + "' -c:v libx264 -crf 8 -pix_fmt yuv420p -f matroska - > '" +
                    (dir / "piped.mkv").string() + "'";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  write_video(dir / "normal.webm", src, {});
  for (const char* name : {"piped.mkv", "normal.webm"}) {
    for (size_t memory : {size_t{64} << 20, size_t{40000}}) {
      SampleOptions o;
      o.frames = 10, o.height = o.width = 16;
      o.decode_memory_bytes = memory;
      auto r = read_clips(dir / name, {o});
      ASSERT_TRUE(r[0].clip) << r[0].reason;
      const Clip& c = *r[0].clip;
      EXPECT_EQ(c.source_frame_index, indices_for(400, 10)) << name << " memory " << memory;
      const bool second_pass = std::string(name) == "piped.mkv" && memory < 100000;
      EXPECT_EQ(r[0].passes, second_pass ? 2 : 1) << name << " memory " << memory;
      expect_frames_match_indices(c, 10.0);
    }
  }
}

TEST(ReadClip, SegmentsLateInAVideoAreReachedBySeeking) {
  // 20 s at 12 fps with a key frame every second (as ActivityNet videos): a
  // segment from 12.5 s is read from the key frame before it, and its frame
  // indices and pixels are those of the whole video.
  fs::path dir = temp_dir("seek");
  Clip src = numbered_clip(240, 16, 16);
  std::ofstream(dir / "raw.rgb", std::ios::binary)
      .write(reinterpret_cast<const char*>(src.rgb.data()), src.rgb.size());
  std::string cmd = ffmpeg_binary() +
                    " -nostdin -loglevel error -y -f rawvideo -pix_fmt rgb24 -s 16x16 -r 12 -i '" +
                    (dir / "raw.rgb").string() + "' -c:v libvpx-vp9 -crf 10 -b:v 0 -g 12 -pix_fmt yuv420p '" +
                    (dir / "long.webm").string() + "'";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  SampleOptions o;
  o.frames = 6, o.height = o.width = 16;
  o.start_s = 12.5, o.end_s = 17.0;  // frames 150..203
  SampleOptions whole = o;
  whole.start_s.reset(), whole.end_s.reset();
  SampleOptions past = o;
  past.start_s = 30.0, past.end_s = 40.0;
  auto r = read_clips(dir / "long.webm", {o});
  ASSERT_TRUE(r[0].clip) << r[0].reason;
  std::vector<int> expect;
  for (int k : indices_for(54, 6)) expect.push_back(150 + k);
  EXPECT_EQ(r[0].clip->source_frame_index, expect);
  expect_frames_match_indices(*r[0].clip, 10.0);
  // Together with a request of the whole video (decoded from the start).
  auto both = read_clips(dir / "long.webm", {o, whole});
  ASSERT_TRUE(both[0].clip && both[1].clip);
  EXPECT_EQ(both[0].clip->source_frame_index, expect);
  EXPECT_EQ(both[1].clip->source_frame_index, indices_for(240, 6));
  auto none = read_clips(dir / "long.webm", {past});
  EXPECT_FALSE(none[0].clip);
  EXPECT_NE(none[0].reason.find("has no frames"), std::string::npos) << none[0].reason;
}

TEST(ReadClip, FrameFolderIsSortedNumerically) {
  fs::path dir = temp_dir("folder");
  fs::create_directories(dir / "f");
  Clip src = numbered_clip(12, 20, 20);
  for (int t = 0; t < 12; ++t) {
    cv::Mat rgb(20, 20, CV_8UC3, src.frame(t)), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    cv::imwrite((dir / "f" / ("img_" + std::to_string(t + 1) + ".png")).string(), bgr);
  }
  std::ofstream(dir / "f" / "notes.txt") << "not a frame";
  ASSERT_TRUE(looks_like_clip(dir / "f"));
  SampleOptions o;
  o.frames = 4, o.height = o.width = 10;
  Clip c = read_clip(dir / "f", o);
  EXPECT_EQ(c.source_frame_index, indices_for(12, 4));
  expect_frames_match_indices(c, 0.5);  // lossless PNG, flat colour
}

// Names with two numbers (camera and frame): the last one orders the frames,
// and both readers (sampled clips and every frame) see the same order.
TEST(FrameFolder, TwoNumbersInNamesOrderByTheLastForBothReaders) {
  fs::path dir = temp_dir("two_numbers");
  Clip src = numbered_clip(12, 20, 20);
  for (int t = 0; t < 12; ++t) {
    cv::Mat rgb(20, 20, CV_8UC3, src.frame(t)), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    cv::imwrite((dir / ("cam1_frame" + std::to_string(t + 1) + ".png")).string(), bgr);
  }
  const std::vector<fs::path> files = list_frame_images(dir);
  ASSERT_EQ(files.size(), 12u);
  for (int t = 0; t < 12; ++t) EXPECT_EQ(files[t].filename(), "cam1_frame" + std::to_string(t + 1) + ".png");

  SampleOptions o;
  o.frames = 4, o.height = o.width = 10;
  const Clip c = read_clip(dir, o);
  EXPECT_EQ(c.source_frame_index, indices_for(12, 4));
  expect_frames_match_indices(c, 0.5);

  const FrameSequence seq = read_all_frames(dir);
  ASSERT_EQ(seq.frames.size(), 12u);
  for (int t = 0; t < 12; ++t) {
    const cv::Scalar m = cv::mean(seq.frames[t]);  // BGR
    EXPECT_NEAR(m[2], (8 * t) % 256, 0.5) << "frame " << t;
  }
}

TEST(ReadAllFrames, FittedFramesAreTheFramesReadClipSamples) {
  // The one reader of every frame, fitted to the model's size, gives the
  // frames read_clip samples: the same pixels from a frame folder, the same
  // frames (decoders may round colours apart) from a video, segments alike.
  fs::path dir = temp_dir("fitted");
  const Clip src = numbered_clip(48, 24, 40);
  fs::create_directories(dir / "frames");
  for (int t = 0; t < src.frames; ++t) {
    cv::Mat rgb(src.height, src.width, CV_8UC3, const_cast<uint8_t*>(src.frame(t))), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    cv::rectangle(bgr, cv::Rect(t % 30, 4, 6, 6), cv::Scalar(255, 255, 255), cv::FILLED);  // a moving square
    cv::imwrite((dir / "frames" / (std::to_string(t) + ".png")).string(), bgr);
  }
  write_video(dir / "s.webm", src, {});  // 12 fps, 4 s
  for (const fs::path source : {dir / "frames", dir / "s.webm"}) {
    SampleOptions o;
    o.frames = 5, o.height = o.width = 16, o.center_crop = true;
    o.start_s = 1.0, o.end_s = 3.0;  // frames 12..35
    const Clip sampled = read_clip(source, o);
    ReadFramesOptions r;
    r.fit_width = r.fit_height = 16, r.fit_center_crop = true;
    r.start_s = o.start_s, r.end_s = o.end_s;
    const Clip all = to_clip(read_all_frames(source, r));
    ASSERT_EQ(all.frames, 24) << source;
    ASSERT_EQ(all.height, 16);
    ASSERT_EQ(all.width, 16);
    for (int t = 0; t < all.frames; ++t) EXPECT_EQ(all.source_frame_index[t], 12 + t) << source;
    for (int t = 0; t < sampled.frames; ++t) {
      const int k = sampled.source_frame_index[t] - 12;
      ASSERT_GE(k, 0);
      const uint8_t* a = sampled.frame(t);
      const uint8_t* b = all.frame(k);
      double diff = 0;
      for (size_t i = 0; i < sampled.frame_bytes(); ++i) diff += std::abs(int(a[i]) - int(b[i]));
      diff /= static_cast<double>(sampled.frame_bytes());
      if (source.extension().empty()) EXPECT_EQ(diff, 0.0) << "frame " << k + 12 << " of " << source;
      else EXPECT_LT(diff, 3.0) << "frame " << k + 12 << " of " << source;
    }
  }
  EXPECT_EQ(fit_frame(cv::Mat(30, 50, CV_8UC3, cv::Scalar(1, 2, 3)), 8, 6).size(), cv::Size(8, 6));
}

TEST(MediaFiles, OneListOfExtensionsAnyCase) {
  EXPECT_TRUE(is_video_file("a/b.webm"));
  EXPECT_TRUE(is_video_file("clip.MP4"));
  EXPECT_FALSE(is_video_file("frame.png"));
  EXPECT_TRUE(is_image_file("frame.JPG"));
  EXPECT_FALSE(is_image_file("clip.mkv"));
}

TEST(ReadClip, BrokenSourcesNameTheReason) {
  fs::path dir = temp_dir("broken");
  auto reason = [](const fs::path& p, int frames) {
    SampleOptions o;
    o.frames = frames, o.height = o.width = 8;
    auto r = read_clips(p, {o});
    EXPECT_FALSE(r[0].clip) << p;
    try {
      read_clip(p, o);
      ADD_FAILURE() << "no error for " << p;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(p.string()), std::string::npos) << e.what();
    }
    return r[0].reason;
  };
  EXPECT_EQ(reason(dir / "nope.webm", 5), "missing file");

  fs::create_directories(dir / "empty");
  EXPECT_EQ(reason(dir / "empty", 5), "empty frame folder (no jpg/png images)");

  write_video(dir / "short.webm", numbered_clip(6, 16, 16), {});
  EXPECT_EQ(reason(dir / "short.webm", 10), "fewer frames than needed: has 6, needs 10");

  write_video(dir / "long.webm", numbered_clip(120, 64, 64), {});
  auto size = fs::file_size(dir / "long.webm");
  fs::copy_file(dir / "long.webm", dir / "truncated.webm");
  fs::resize_file(dir / "truncated.webm", size / 2);
  EXPECT_EQ(reason(dir / "truncated.webm", 10).rfind("fails to decode", 0), 0u);

  std::ofstream(dir / "garbage.mp4") << "this is not a video at all";
  EXPECT_EQ(reason(dir / "garbage.mp4", 5).rfind("fails to decode", 0), 0u);

  fs::create_directories(dir / "bad_frames");
  for (int i = 1; i <= 6; ++i) {
    cv::Mat m(8, 8, CV_8UC3, cv::Scalar(i, i, i));
    cv::imwrite((dir / "bad_frames" / (std::to_string(i) + ".jpg")).string(), m);
  }
  std::ofstream(dir / "bad_frames" / "6.jpg", std::ios::trunc) << "broken";
  EXPECT_EQ(reason(dir / "bad_frames", 6), "unreadable image '6.jpg'");
}

TEST(ReadStill, RepeatsTheImage) {
  fs::path dir = temp_dir("still");
  cv::Mat bgr(30, 40, CV_8UC3, cv::Scalar(200, 100, 50));  // B G R
  cv::imwrite((dir / "s.png").string(), bgr);
  SampleOptions o;
  o.frames = 5, o.height = o.width = 8;
  Clip c = read_still(dir / "s.png", o);
  EXPECT_EQ(c.frames, 5);
  for (int t = 0; t < 5; ++t) {
    EXPECT_EQ(c.frame(t)[0], 50);
    EXPECT_EQ(c.frame(t)[2], 200);
  }
  EXPECT_THROW(read_still(dir / "none.png", o), Error);
}

#include "video/frame_sequence.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "util/error.h"
#include "util/progress.h"
#include "video/clip.h"
#include "video/media_files.h"
#include "video/video_capture.h"

namespace episodic {
namespace fs = std::filesystem;
namespace {

class Collector {
 public:
  Collector(const fs::path& source, const ReadFramesOptions& opt, FrameSequence& seq)
      : source_(source), opt_(opt), seq_(seq) {}

  void add(const cv::Mat& frame) {
    if (frame.empty())
      throw Error("'" + source_.string() + "': frame " + std::to_string(seq_.frames.size()) + " is empty");
    cv::Mat bgr;
    if (frame.channels() == 3) bgr = frame;
    else if (frame.channels() == 1) cv::cvtColor(frame, bgr, cv::COLOR_GRAY2BGR);
    else if (frame.channels() == 4) cv::cvtColor(frame, bgr, cv::COLOR_BGRA2BGR);
    else
      throw Error("'" + source_.string() + "': frame with " + std::to_string(frame.channels()) +
                  " channels, expected 1, 3 or 4");
    if (bgr.depth() != CV_8U) bgr.convertTo(bgr, CV_8U);
    if (opt_.fit_width > 0 && opt_.fit_height > 0) {
      if (seq_.frames.empty()) {
        seq_.source_width = bgr.cols;
        seq_.source_height = bgr.rows;
      }
      check_count();
      seq_.frames.push_back(fit_frame(bgr, opt_.fit_width, opt_.fit_height, opt_.fit_center_crop));
      return;
    }
    if (seq_.frames.empty()) {
      seq_.source_width = bgr.cols;
      seq_.source_height = bgr.rows;
      const int side = std::max(bgr.cols, bgr.rows);
      if (opt_.max_side > 0 && side > opt_.max_side) {
        seq_.scale = static_cast<double>(opt_.max_side) / side;
        size_ = cv::Size(std::max(1, static_cast<int>(std::lround(bgr.cols * seq_.scale))),
                         std::max(1, static_cast<int>(std::lround(bgr.rows * seq_.scale))));
      } else {
        size_ = bgr.size();
      }
    } else if (bgr.cols != seq_.source_width || bgr.rows != seq_.source_height) {
      throw Error("'" + source_.string() + "': frame " + std::to_string(seq_.frames.size()) + " is " +
                  std::to_string(bgr.cols) + "x" + std::to_string(bgr.rows) + ", expected " +
                  std::to_string(seq_.source_width) + "x" + std::to_string(seq_.source_height) +
                  " like the first frame");
    }
    check_count();
    cv::Mat out;
    if (size_ != bgr.size()) cv::resize(bgr, out, size_, 0, 0, cv::INTER_AREA);
    else out = bgr.clone();
    seq_.frames.push_back(out);
  }

 private:
  void check_count() const {
    if (static_cast<int>(seq_.frames.size()) >= opt_.max_frames)
      throw Error("'" + source_.string() + "': more than " + std::to_string(opt_.max_frames) +
                  " frames; read a segment (start/end) or raise max_frames");
  }

  const fs::path& source_;
  const ReadFramesOptions& opt_;
  FrameSequence& seq_;
  cv::Size size_;
};

}  // namespace

FrameSequence read_all_frames(const fs::path& source, const ReadFramesOptions& opt) {
  EPISODIC_CHECK(opt.max_frames > 0, "max_frames=" << opt.max_frames);
  if (opt.start_s && opt.end_s && *opt.end_s <= *opt.start_s)
    throw Error("'" + source.string() + "': segment end " + std::to_string(*opt.end_s) +
                " s is not after its start " + std::to_string(*opt.start_s) + " s");
  std::error_code ec;
  if (!fs::exists(source, ec))
    throw Error("cannot read frames from '" + source.string() + "': no such file or folder");
  FrameSequence seq;
  Collector collect(source, opt, seq);
  std::unique_ptr<Progress> bar;
  const double t0 = opt.start_s.value_or(0.0);
  const double t1 = opt.end_s.value_or(std::numeric_limits<double>::infinity());

  if (fs::is_directory(source)) {
    const std::vector<fs::path> files = list_frame_images(source);
    if (files.empty())
      throw Error("cannot read frames from folder '" + source.string() + "': it holds no jpg/png/bmp image");
    EPISODIC_CHECK(opt.folder_fps > 0, "folder_fps=" << opt.folder_fps);
    if (opt.progress)
      bar = std::make_unique<Progress>("read frames", static_cast<int64_t>(files.size()), "frames");
    seq.fps = opt.folder_fps;
    seq.start_s = t0;
    for (size_t i = 0; i < files.size(); ++i) {
      const double t = static_cast<double>(i) / seq.fps;
      if (t + 1e-9 < t0) continue;
      if (t >= t1 - 1e-9) break;
      cv::Mat img = cv::imread(files[i].string(), cv::IMREAD_COLOR);
      if (img.empty())
        throw Error("cannot read image '" + files[i].string() + "' in frame folder '" + source.string() +
                    "': not a decodable image");
      if (seq.frames.empty()) seq.first_index = static_cast<int>(i);
      collect.add(img);
      if (bar) bar->advance();
    }
  } else {
    cv::VideoCapture cap;
    if (auto why = open_video_capture(source, cap))
      throw Error("cannot open video '" + source.string() + "': " + *why);
    double fps = cap.get(cv::CAP_PROP_FPS);
    if (opt.progress) {
      // The container's frame count is a hint (often off); the bar is for the eye only.
      const double hint = cap.get(cv::CAP_PROP_FRAME_COUNT);
      bar = std::make_unique<Progress>("read frames", hint > 0 ? static_cast<int64_t>(hint) : 0, "frames");
    }
    if (!(fps > 0 && fps < 1000)) fps = opt.folder_fps;
    seq.fps = fps;
    bool first = true;
    double prev_ts = -1;
    cv::Mat frame;
    for (long long index = 0;; ++index) {
      if (!grab_frame(cap)) break;
      // The container's timestamp, as video/clip.h uses for segments; the
      // frame count at the frame rate where it is missing or repeated.
      double t = cap.get(cv::CAP_PROP_POS_MSEC) / 1000.0;
      if (index > 0 && !(t > prev_ts)) t = prev_ts + 1.0 / fps;
      if (index == 0 && !(t >= 0)) t = 0;
      prev_ts = t;
      if (t + 1e-6 < t0) continue;
      if (t >= t1 - 1e-6) break;
      if (!cap.retrieve(frame) || frame.empty())
        throw Error("cannot decode frame " + std::to_string(index) + " of video '" + source.string() + "'");
      if (first) {
        seq.start_s = t;
        seq.first_index = static_cast<int>(index);
        first = false;
      }
      collect.add(frame);
      if (bar) bar->advance();
    }
  }
  if (bar) bar->finish();
  if (seq.frames.empty())
    throw Error("no frame read from '" + source.string() + "'" +
                (opt.start_s || opt.end_s ? " in the requested segment" : ""));
  return seq;
}

Clip to_clip(const FrameSequence& seq) {
  EPISODIC_CHECK(!seq.frames.empty(), "to_clip of an empty frame sequence");
  Clip c;
  c.frames = static_cast<int>(seq.frames.size());
  c.height = seq.frames[0].rows;
  c.width = seq.frames[0].cols;
  c.rgb.resize(c.frame_bytes() * c.frames);
  c.source_frame_index.resize(c.frames);
  for (int t = 0; t < c.frames; ++t) {
    cv::Mat dst(c.height, c.width, CV_8UC3, c.frame(t));
    cv::cvtColor(seq.frames[t], dst, cv::COLOR_BGR2RGB);
    c.source_frame_index[t] = seq.first_index + t;
  }
  return c;
}

}  // namespace episodic

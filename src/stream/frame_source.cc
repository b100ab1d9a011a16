#include "stream/frame_source.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <thread>

#include "stream/bounded_queue.h"
#include "util/error.h"
#include "video/frame_sequence.h"
#include "video/media_files.h"

namespace episodic {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

const char* source_kind_name(SourceKind k) {
  switch (k) {
    case SourceKind::kFile: return "file";
    case SourceKind::kFolder: return "folder";
    case SourceKind::kCamera: return "camera";
    case SourceKind::kStream: return "stream";
  }
  return "?";
}

namespace {

bool all_digits(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](unsigned char c) { return std::isdigit(c); });
}

int camera_index(const std::string& s) {
  const std::string prefix = "/dev/video";
  return std::atoi(s.compare(0, prefix.size(), prefix) == 0 ? s.c_str() + prefix.size() : s.c_str());
}

// fit_frame (as read_clip fits frames), then BGR → RGB into dst (H*W*3 bytes).
void fit_rgb(const cv::Mat& bgr, const StreamOptions& o, uint8_t* dst) {
  const cv::Mat fitted = fit_frame(bgr, o.width, o.height, o.center_crop);
  cv::Mat out(o.height, o.width, CV_8UC3, dst);
  if (fitted.channels() == 1) cv::cvtColor(fitted, out, cv::COLOR_GRAY2RGB);
  else cv::cvtColor(fitted, out, cv::COLOR_BGR2RGB);
}

}  // namespace

struct FrameSource::Impl {
  std::string source, name;
  SourceKind kind = SourceKind::kFile;
  bool live = false;
  StreamOptions opt;
  cv::VideoCapture cap;
  std::vector<fs::path> images;
  std::unique_ptr<BoundedQueue<StreamFrame>> queue;
  std::thread reader;
  std::atomic<bool> stopping{false};
  mutable std::mutex mu;  // stats, error
  StreamStats stats;
  std::string error;
  std::mutex sleep_mu;
  std::condition_variable sleep_cv;
  bool have_t0 = false;
  Clock::time_point t0;
  double epoch0 = 0;

  bool open_capture() {
    cap.release();
    try {
      if (kind == SourceKind::kCamera) return cap.open(camera_index(source), cv::CAP_V4L2) && cap.isOpened();
      if (live) {
        const std::vector<int> params = {cv::CAP_PROP_OPEN_TIMEOUT_MSEC, 5000, cv::CAP_PROP_READ_TIMEOUT_MSEC,
                                         5000};
        return cap.open(source, cv::CAP_FFMPEG, params) && cap.isOpened();
      }
      return cap.open(source, cv::CAP_FFMPEG) && cap.isOpened();
    } catch (const cv::Exception&) {
      return false;
    }
  }
  // Sleeps up to s seconds; false when stopping.
  bool sleep_for(double s) {
    std::unique_lock<std::mutex> lock(sleep_mu);
    sleep_cv.wait_for(lock, std::chrono::duration<double>(s), [&] { return stopping.load(); });
    return !stopping.load();
  }
  // Opens with back-off until it works or `timeout_s` pass.
  bool open_with_backoff(double timeout_s) {
    const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
    double backoff = opt.backoff_initial_s;
    while (!stopping.load()) {
      if (open_capture()) return true;
      if (Clock::now() >= deadline) return false;
      if (!sleep_for(std::min(backoff, std::chrono::duration<double>(deadline - Clock::now()).count())))
        return false;
      backoff = std::min(2 * backoff, opt.backoff_max_s);
    }
    return false;
  }
  StreamFrame make_frame(const cv::Mat& bgr, double t, int64_t index) {
    StreamFrame f;
    f.t = t;
    f.index = index;
    f.rgb.resize(static_cast<size_t>(opt.width) * opt.height * 3);
    fit_rgb(bgr, opt, f.rgb.data());
    return f;
  }
  void fail(const std::string& why) {
    std::lock_guard<std::mutex> lock(mu);
    error = why;
  }
  void count_received() {
    std::lock_guard<std::mutex> lock(mu);
    ++stats.received;
  }

  void read_file() {
    const double fps = cap.get(cv::CAP_PROP_FPS);
    const double step = fps > 0 ? 1.0 / fps : 1.0 / 25;
    double prev_ts = -1;
    cv::Mat frame;
    for (int64_t i = 0; !stopping.load(); ++i) {
      bool ok = false;
      try {
        ok = cap.grab();
      } catch (const cv::Exception&) {
        ok = false;
      }
      if (!ok) break;
      double ts = cap.get(cv::CAP_PROP_POS_MSEC) / 1000.0;
      if (i > 0 && !(ts > prev_ts)) ts = prev_ts + step;  // missing or repeated pts, as read_clip
      prev_ts = ts;
      count_received();
      if (ts < opt.skip_until_s - 1e-6) continue;
      if (!cap.retrieve(frame) || frame.empty()) {
        fail("frame " + std::to_string(i) + " cannot be decoded");
        break;
      }
      if (!queue->push(make_frame(frame, ts, i))) break;
    }
  }
  void read_folder() {
    const double fps = opt.folder_fps > 0 ? opt.folder_fps : 12.0;
    for (size_t i = 0; i < images.size() && !stopping.load(); ++i) {
      const double ts = static_cast<double>(i) / fps;
      count_received();
      if (ts < opt.skip_until_s - 1e-6) continue;
      cv::Mat img = cv::imread(images[i].string(), cv::IMREAD_COLOR);
      if (img.empty()) {
        fail("unreadable image '" + images[i].filename().string() + "'");
        break;
      }
      if (!queue->push(make_frame(img, ts, static_cast<int64_t>(i)))) break;
    }
  }
  void read_live() {
    cv::Mat frame;
    int64_t index = 0;
    while (!stopping.load()) {
      bool ok = false;
      try {
        ok = cap.read(frame) && !frame.empty();
      } catch (const cv::Exception&) {
        ok = false;
      }
      if (!ok) {
        if (stopping.load()) break;
        cap.release();
        if (!open_with_backoff(opt.reconnect_timeout_s)) break;
        std::lock_guard<std::mutex> lock(mu);
        ++stats.reconnects;
        continue;
      }
      const auto now = Clock::now();
      if (!have_t0) {
        have_t0 = true;
        t0 = now;
        epoch0 = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
      }
      count_received();
      queue->push(make_frame(frame, std::chrono::duration<double>(now - t0).count(), index++));
    }
  }
  void run() {
    try {
      if (kind == SourceKind::kFolder) read_folder();
      else if (live) read_live();
      else read_file();
    } catch (const std::exception& e) {
      fail(e.what());
    }
    queue->close();
  }
};

SourceKind FrameSource::classify(const std::string& s) {
  if (s.compare(0, 10, "/dev/video") == 0 || all_digits(s)) return SourceKind::kCamera;
  if (s.find("://") != std::string::npos) return SourceKind::kStream;
  std::error_code ec;
  const auto st = fs::status(s, ec);
  if (fs::is_directory(st)) return SourceKind::kFolder;
  if (fs::is_fifo(st) || fs::is_character_file(st) || fs::is_socket(st)) return SourceKind::kStream;
  return SourceKind::kFile;
}

FrameSource::FrameSource(const std::string& source, const StreamOptions& opt)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  if (opt.width < 1 || opt.height < 1)
    throw Error("stream frames need a positive size, got " + std::to_string(opt.width) + "x" +
                std::to_string(opt.height));
  m.source = source;
  m.opt = opt;
  m.kind = classify(source);
  m.live = m.kind == SourceKind::kCamera || m.kind == SourceKind::kStream || opt.force_live;
  m.name = source;
  std::error_code ec;
  if (m.kind == SourceKind::kFile || m.kind == SourceKind::kFolder) {
    if (!fs::exists(source, ec)) throw Error("no such file or folder '" + source + "'");
    m.name = fs::absolute(source, ec).lexically_normal().string();
  }
  if (m.kind == SourceKind::kFolder) {
    m.images = list_frame_images(source);
    if (m.images.empty()) throw Error("frame folder '" + source + "' holds no jpg/png images");
    m.stats.fps = opt.folder_fps;
    m.stats.duration_s = static_cast<double>(m.images.size()) / (opt.folder_fps > 0 ? opt.folder_fps : 12.0);
  } else {
    // FFmpeg's own messages about a damaged stream duplicate the errors given here.
    ::setenv("OPENCV_FFMPEG_LOGLEVEL", "0", 0);
    const bool ok = m.live ? m.open_with_backoff(opt.reconnect_timeout_s) : m.open_capture();
    if (!ok)
      throw Error(std::string("cannot open ") + source_kind_name(m.kind) + " '" + source + "'" +
                  (m.live ? " (tried for " + std::to_string(static_cast<int>(opt.reconnect_timeout_s)) + " s)"
                          : ": not a video that FFmpeg can open"));
    m.stats.fps = m.cap.get(cv::CAP_PROP_FPS);
    const double frames = m.cap.get(cv::CAP_PROP_FRAME_COUNT);
    if (!m.live && m.stats.fps > 0 && frames > 0) m.stats.duration_s = frames / m.stats.fps;
  }
  m.queue = std::make_unique<BoundedQueue<StreamFrame>>(opt.buffer_frames,
                                                        m.live ? Overflow::kDropOldest : Overflow::kBlock);
  m.reader = std::thread([&m] { m.run(); });
}

FrameSource::~FrameSource() {
  stop();
  if (impl_->reader.joinable()) impl_->reader.join();
}

FrameSource::Next FrameSource::next(StreamFrame& out, double timeout_s) {
  switch (impl_->queue->pop(out, timeout_s)) {
    case PopResult::kItem: return Next::kFrame;
    case PopResult::kTimeout: return Next::kTimeout;
    case PopResult::kClosed: return Next::kEnd;
  }
  return Next::kEnd;
}

void FrameSource::stop() {
  impl_->stopping.store(true);
  {
    std::lock_guard<std::mutex> lock(impl_->sleep_mu);
    impl_->sleep_cv.notify_all();
  }
  impl_->queue->close_and_clear();
}

SourceKind FrameSource::kind() const { return impl_->kind; }
bool FrameSource::live() const { return impl_->live; }
const std::string& FrameSource::name() const { return impl_->name; }
double FrameSource::epoch_start_s() const { return impl_->live ? impl_->epoch0 : 0.0; }

StreamStats FrameSource::stats() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  StreamStats s = impl_->stats;
  s.dropped = impl_->queue->dropped();
  return s;
}

std::string FrameSource::error() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->error;
}

}  // namespace episodic

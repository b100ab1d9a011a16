extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/imgutils.h>
#include <libavutil/log.h>
#include <libswscale/swscale.h>
}

#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <cstdlib>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "util/error.h"
#include "util/strings.h"
#include "video/clip.h"
#include "video/frame_sequence.h"
#include "video/media_files.h"
#include "video/video_capture.h"

namespace episodic {
namespace fs = std::filesystem;

namespace {


cv::Mat fit(const cv::Mat& bgr, const SampleOptions& o) {
  return fit_frame(bgr, o.width, o.height, o.center_crop);
}

void check_options(const SampleOptions& o) {
  if (o.frames < 1) throw Error("sampling needs at least 1 frame, got frames=" + std::to_string(o.frames));
  if (o.height < 1 || o.width < 1)
    throw Error("sampling needs a positive output size, got " + std::to_string(o.width) + "x" +
                std::to_string(o.height));
  if (o.start_s && o.end_s && *o.end_s <= *o.start_s) {
    std::ostringstream os;
    os << "segment end " << *o.end_s << " s is not after its start " << *o.start_s << " s";
    throw Error(os.str());
  }
}

Clip make_clip(const SampleOptions& o) {
  Clip c;
  c.frames = o.frames;
  c.height = o.height;
  c.width = o.width;
  c.rgb.assign(c.frame_bytes() * o.frames, 0);
  c.source_frame_index.assign(o.frames, -1);
  return c;
}

void put_frame(Clip& c, int t, const cv::Mat& bgr_fitted) {
  cv::Mat dst(c.height, c.width, CV_8UC3, c.frame(t));
  cv::cvtColor(bgr_fitted, dst, cv::COLOR_BGR2RGB);
}

std::string too_few(int have, int need, const SampleOptions& o) {
  std::ostringstream os;
  os << "fewer frames than needed: has " << have << ", needs " << need;
  if (o.start_s || o.end_s)
    os << " (in segment [" << o.start_s.value_or(0.0) << ", "
       << (o.end_s ? std::to_string(*o.end_s) : std::string("end")) << "] s)";
  return os.str();
}

// ---------------------------------------------------------------- frame folders

ClipResult sample_folder(const std::vector<fs::path>& images, const SampleOptions& o) {
  ClipResult r;
  int first = 0, count = static_cast<int>(images.size());
  if (o.start_s || o.end_s) {
    double fps = o.frame_folder_fps > 0 ? o.frame_folder_fps : 12.0;
    int a = static_cast<int>(std::ceil(o.start_s.value_or(0.0) * fps - 1e-9));
    int b = o.end_s ? static_cast<int>(std::ceil(*o.end_s * fps - 1e-9)) : count;
    a = std::max(a, 0);
    b = std::min(b, count);
    first = a;
    count = std::max(0, b - a);
  }
  if (count < o.frames) {
    r.reason = too_few(count, o.frames, o);
    return r;
  }
  Clip c = make_clip(o);
  auto idx = sample_frame_indices(count, o.frames);
  for (int t = 0; t < o.frames; ++t) {
    const fs::path& p = images[first + idx[t]];
    cv::Mat img = cv::imread(p.string(), cv::IMREAD_COLOR);
    if (img.empty()) {
      r.reason = "unreadable image '" + p.filename().string() + "'";
      return r;
    }
    put_frame(c, t, fit(img, o));
    c.source_frame_index[t] = first + idx[t];
  }
  r.clip = std::move(c);
  return r;
}

// ---------------------------------------------------------------- video files

// A video decoded with FFmpeg's libraries directly: frames stay in the
// decoder's own format (reference-counted AVFrames, no copy) and only the
// frames a request keeps are converted to BGR, so a clip costs little more
// than `ffmpeg -f null`. Segments inside long videos are reached by seeking
// to the key frame before them instead of decoding from the start.
using FramePtr = std::shared_ptr<AVFrame>;

class AvReader {
 public:
  ~AvReader() {
    if (sws_) sws_freeContext(sws_);
    avcodec_free_context(&dec_);
    avformat_close_input(&fmt_);
    av_packet_free(&pkt_);
  }
  bool open(const fs::path& path, std::string& why) {
    if (avformat_open_input(&fmt_, path.c_str(), nullptr, nullptr) < 0) {
      why = "fails to decode: not a video that FFmpeg can open";
      return false;
    }
    if (avformat_find_stream_info(fmt_, nullptr) < 0) {
      why = "fails to decode: FFmpeg finds no stream information";
      return false;
    }
    const AVCodec* codec = nullptr;
    stream_ = av_find_best_stream(fmt_, AVMEDIA_TYPE_VIDEO, -1, -1, &codec, 0);
    if (stream_ < 0 || codec == nullptr) {
      why = "fails to decode: no video stream FFmpeg can decode";
      return false;
    }
    AVStream* st = fmt_->streams[stream_];
    dec_ = avcodec_alloc_context3(codec);
    if (!dec_ || avcodec_parameters_to_context(dec_, st->codecpar) < 0) {
      why = "fails to decode: cannot set up the decoder";
      return false;
    }
    dec_->thread_count = 0;  // FFmpeg's choice, as the ffmpeg tool
    if (avcodec_open2(dec_, codec, nullptr) < 0) {
      why = "fails to decode: cannot open the " + std::string(codec->name) + " decoder";
      return false;
    }
    pkt_ = av_packet_alloc();
    tb_ = av_q2d(st->time_base);
    AVRational r = st->avg_frame_rate.num > 0 ? st->avg_frame_rate : st->r_frame_rate;
    fps_ = r.num > 0 && r.den > 0 ? av_q2d(r) : 0;
    start_ = st->start_time != AV_NOPTS_VALUE ? st->start_time * tb_ : 0;
    if (st->nb_frames > 0) {
      frames_ = static_cast<double>(st->nb_frames);
    } else if (fps_ > 0) {
      double d = st->duration != AV_NOPTS_VALUE     ? st->duration * tb_
                 : fmt_->duration != AV_NOPTS_VALUE ? fmt_->duration / double(AV_TIME_BASE)
                                                    : 0;
      frames_ = d * fps_;
    }
    return true;
  }
  double fps() const { return fps_; }
  double frame_count() const { return frames_; }  // the container's estimate, 0 = unknown

  // Seeks to the key frame at or before `t` seconds (stream time from its
  // start). False when the container cannot seek.
  bool seek(double t) {
    const int64_t ts = static_cast<int64_t>((t + start_) / tb_);
    if (av_seek_frame(fmt_, stream_, ts, AVSEEK_FLAG_BACKWARD) < 0) return false;
    avcodec_flush_buffers(dec_);
    eof_ = false;
    return true;
  }

  // The next decoded frame (nullptr at the end); `ts` its time in seconds
  // from the stream's start (NaN when it carries none). `error` is set when
  // the stream is damaged in a way the decoder reports.
  FramePtr next(double& ts, bool& error) {
    error = false;
    for (;;) {
      FramePtr f(av_frame_alloc(), [](AVFrame* p) { av_frame_free(&p); });
      int rc = avcodec_receive_frame(dec_, f.get());
      if (rc == 0) {
        const int64_t pts = f->best_effort_timestamp;
        ts = pts == AV_NOPTS_VALUE ? std::numeric_limits<double>::quiet_NaN() : pts * tb_ - start_;
        return f;
      }
      if (rc == AVERROR_EOF) return nullptr;
      if (rc != AVERROR(EAGAIN)) {
        error = true;
        return nullptr;
      }
      if (eof_) return nullptr;
      // Feed the next packet of our stream.
      for (;;) {
        rc = av_read_frame(fmt_, pkt_);
        if (rc < 0) {
          eof_ = true;
          avcodec_send_packet(dec_, nullptr);  // drain
          break;
        }
        if (pkt_->stream_index != stream_) {
          av_packet_unref(pkt_);
          continue;
        }
        rc = avcodec_send_packet(dec_, pkt_);
        av_packet_unref(pkt_);
        if (rc < 0 && rc != AVERROR(EAGAIN)) ++bad_packets_;
        break;
      }
    }
  }
  int bad_packets() const { return bad_packets_; }

  // BGR at the frame's own size (for fit()).
  cv::Mat to_bgr(const AVFrame& f) {
    // libswscale's vector code writes whole blocks and may pass the end of a
    // row: rows 64-byte aligned, and spare rows below.
    const int row = (f.width * 3 + 63) / 64 * 64;
    cv::Mat buf(f.height + 2, row + 64, CV_8UC1);
    cv::Mat out = buf(cv::Rect(0, 0, f.width * 3, f.height)).reshape(3);
    sws_ = sws_getCachedContext(sws_, f.width, f.height, static_cast<AVPixelFormat>(f.format), f.width,
                                f.height, AV_PIX_FMT_BGR24, SWS_BICUBIC, nullptr, nullptr, nullptr);
    if (!sws_) throw Error("cannot convert frames of pixel format " + std::to_string(f.format));
    uint8_t* dst[4] = {out.data, nullptr, nullptr, nullptr};
    int stride[4] = {static_cast<int>(out.step[0]), 0, 0, 0};
    sws_scale(sws_, f.data, f.linesize, 0, f.height, dst, stride);
    return out;
  }

 private:
  AVFormatContext* fmt_ = nullptr;
  AVCodecContext* dec_ = nullptr;
  AVPacket* pkt_ = nullptr;
  SwsContext* sws_ = nullptr;
  int stream_ = -1;
  double tb_ = 0, fps_ = 0, frames_ = 0, start_ = 0;
  bool eof_ = false;
  int bad_packets_ = 0;
};

size_t frame_bytes_bgr(const AVFrame& f) { return static_cast<size_t>(f.width) * f.height * 3; }

// One sampling request during a decoding pass.
struct Request {
  SampleOptions opt;
  double start = 0, end = std::numeric_limits<double>::infinity();
  int first_abs = -1;    // absolute index of the segment's first frame
  int count = 0;         // frames seen inside the segment
  bool keep_all = true;  // still keeping every frame (under the budget)
  size_t budget_frames = 0;
  // Candidate intervals [lo_i, hi_i] per output frame for counts near the estimate.
  std::vector<std::pair<int, int>> windows;
  // Segment-relative index -> frame: as decoded (the decoder's own picture,
  // not converted) while keep_all, so that only the picked frames are
  // converted and resized at the end of the pass (the cheaper path for short
  // clips); BGR fitted to the output size otherwise.
  std::map<int, cv::Mat> kept;
  std::map<int, FramePtr> raw;
  size_t raw_bytes = 0;  // bytes of the decoded frames kept while keep_all
  std::set<int> exact;   // second pass: exactly these
  ClipResult result;
  bool done = false;

  bool candidate(int k) const {
    for (const auto& w : windows)
      if (k >= w.first && k <= w.second) return true;
    return false;
  }
  bool wants(int k) const {
    if (!exact.empty()) return exact.count(k) > 0;
    return keep_all || candidate(k);
  }
};

// Candidate intervals for every count N in [lo, hi]: idx_i(N) is monotone in N
// and moves by at most one per step, so each output frame's candidates form
// one interval.
std::vector<std::pair<int, int>> windows_for(int lo, int hi, int n) {
  std::vector<std::pair<int, int>> w;
  if (hi < n || lo > hi) return w;
  lo = std::max(lo, n);
  auto a = sample_frame_indices(lo, n), b = sample_frame_indices(hi, n);
  for (int i = 0; i < n; ++i) w.emplace_back(a[i], b[i]);
  return w;
}

void setup_windows(Request& r, double fps, double est_total, double duration) {
  const int n = r.opt.frames;
  size_t frame_bytes = static_cast<size_t>(r.opt.height) * r.opt.width * 3;
  r.budget_frames = std::max<size_t>(r.opt.decode_memory_bytes / std::max<size_t>(frame_bytes, 1),
                                     static_cast<size_t>(4 * n));
  double est = 0;
  if (r.start > 0 || std::isfinite(r.end)) {
    if (fps > 0) {
      double e = std::isfinite(r.end) ? r.end : duration;
      if (duration > 0) e = std::min(e, duration);
      est = std::max(0.0, (e - r.start) * fps);
    }
  } else {
    est = est_total;
  }
  if (!(est > 0) || !std::isfinite(est)) return;  // no hint: keep-all, then a second pass
  // The window around the estimate: +-25 %, narrowed so that the candidates
  // (about n/2 per counted frame of width) fit in the budget.
  double half = std::max(0.25 * est, 2.0);
  half = std::min(half, std::max(2.0, static_cast<double>(r.budget_frames) / n));
  int lo = static_cast<int>(std::floor(est - half));
  int hi = static_cast<int>(std::ceil(est + half));
  r.windows = windows_for(lo, hi, n);
}

void finish_request(Request& r, const fs::path& source) {
  (void)source;
  const int n = r.opt.frames;
  if (r.count == 0 && (r.start > 0 || std::isfinite(r.end))) {
    std::ostringstream os;
    os << "segment [" << r.start << ", " << r.end << "] s has no frames (outside the video?)";
    r.result.reason = os.str();
    r.done = true;
    return;
  }
  if (r.count < n) {
    r.result.reason = too_few(r.count, n, r.opt);
    r.done = true;
    return;
  }
  auto idx = sample_frame_indices(r.count, n);
  for (int k : idx)
    if (!r.kept.count(k)) {
      r.exact.insert(idx.begin(), idx.end());
      r.kept.clear();
      return;  // needs the second pass
    }
  Clip c = make_clip(r.opt);
  for (int t = 0; t < n; ++t) {
    put_frame(c, t, r.kept.at(idx[t]));
    c.source_frame_index[t] = r.first_abs + idx[t];
  }
  r.kept.clear();
  r.result.clip = std::move(c);
  r.done = true;
}

// One sequential decoding pass serving every request that is not done.
// Returns false (with `why`) when the file cannot be opened at all.
bool decode_pass(const fs::path& source, std::vector<Request>& reqs, bool first_pass, std::string& why) {
  // FFmpeg's own messages about a damaged file duplicate the reason returned
  // here; keep them off the terminal.
  static std::once_flag quiet_ffmpeg;
  std::call_once(quiet_ffmpeg, [] {
    if (!std::getenv("EPISODIC_FFMPEG_LOG")) av_log_set_level(AV_LOG_QUIET);
  });
  AvReader in;
  if (!in.open(source, why)) return false;
  const double fps = in.fps();
  const double est_total = in.frame_count();
  const double duration = (fps > 0 && est_total > 0) ? est_total / fps : 0;
  double stop_at = 0, first_start = std::numeric_limits<double>::infinity();
  bool any_whole = false;
  for (auto& r : reqs) {
    if (r.done) continue;
    if (first_pass) setup_windows(r, fps, est_total, duration);
    r.count = 0;
    r.first_abs = -1;
    r.kept.clear();
    r.raw.clear();
    r.raw_bytes = 0;
    first_start = std::min(first_start, r.start);
    if (std::isfinite(r.end)) stop_at = std::max(stop_at, r.end);
    else any_whole = true;
  }
  const double step = fps > 0 ? 1.0 / fps : 1.0 / 25;
  // Segments that start well into the video: seek to the key frame before the
  // earliest one (frame indices then follow from the timestamps, which needs
  // a frame rate); decoding from the start is kept for the rest.
  int abs_index = 0;
  bool sought = false;
  if (fps > 0 && std::isfinite(first_start) && first_start > 2.0 && in.seek(first_start - 1.0)) sought = true;
  double prev_ts = -1;
  int decoded = 0;
  for (;; ++abs_index) {
    double ts = 0;
    bool error = false;
    FramePtr frame = in.next(ts, error);
    if (!frame) break;
    ++decoded;
    if (sought && decoded == 1 && std::isfinite(ts))
      abs_index = std::max(0, static_cast<int>(std::lround(ts * fps)));
    if (!std::isfinite(ts) || (decoded > 1 && !(ts > prev_ts)))
      ts = prev_ts + step;  // missing or repeated pts
    if (decoded == 1 && !std::isfinite(ts)) ts = 0;
    prev_ts = ts;
    if (!any_whole && ts >= stop_at) break;
    cv::Mat bgr;  // converted once per frame, when a request needs it fitted
    for (auto& r : reqs) {
      if (r.done || ts < r.start - 1e-6 || ts >= r.end - 1e-6) continue;
      int k = r.count++;
      if (r.first_abs < 0) r.first_abs = abs_index;
      if (!r.wants(k)) continue;
      if (r.keep_all && r.exact.empty()) {
        r.raw.emplace(k, frame);
        r.raw_bytes += frame_bytes_bgr(*frame);
        if (r.raw_bytes > r.opt.decode_memory_bytes) {
          // Over budget: from now on keep only candidates near the estimate,
          // fitted to the output size.
          r.keep_all = false;
          for (auto& [i, f] : r.raw)
            if (r.candidate(i) || i == k) r.kept.emplace(i, fit(in.to_bgr(*f), r.opt));
          r.raw.clear();
        }
      } else {
        if (bgr.empty()) bgr = in.to_bgr(*frame);
        r.kept.emplace(k, fit(bgr, r.opt));
      }
    }
  }
  if (decoded == 0 && !sought) {  // after a seek past the end: segments with no frames
    why = "fails to decode: no frame could be decoded";
    return false;
  }
  // A stream that stops far before the frame count its header announces is
  // a truncated or damaged file (small deviations of the count are normal).
  if (any_whole && !sought && est_total > 8 && abs_index < 0.75 * est_total - 1) {
    std::ostringstream os;
    os << "fails to decode: the stream ends after " << abs_index << " of the "
       << static_cast<long long>(est_total) << " frames its header announces (truncated file?)";
    why = os.str();
    return false;
  }
  // The frames still held as decoded: convert the picked ones only.
  for (auto& r : reqs) {
    if (r.done || r.raw.empty()) continue;
    if (r.count >= r.opt.frames)
      for (int k : sample_frame_indices(r.count, r.opt.frames))
        if (auto it = r.raw.find(k); it != r.raw.end() && !r.kept.count(k))
          r.kept.emplace(k, fit(in.to_bgr(*it->second), r.opt));
    r.raw.clear();
  }
  return true;
}

std::vector<ClipResult> sample_video(const fs::path& source, const std::vector<SampleOptions>& requests) {
  std::vector<Request> reqs(requests.size());
  for (size_t i = 0; i < requests.size(); ++i) {
    reqs[i].opt = requests[i];
    if (requests[i].start_s) reqs[i].start = *requests[i].start_s;
    if (requests[i].end_s) reqs[i].end = *requests[i].end_s;
  }
  std::vector<ClipResult> out(requests.size());
  for (int pass = 0; pass < 2; ++pass) {
    std::string why;
    for (auto& r : reqs)
      if (!r.done) ++r.result.passes;
    if (!decode_pass(source, reqs, pass == 0, why)) {
      for (size_t i = 0; i < reqs.size(); ++i)
        if (!reqs[i].done) reqs[i].result.reason = why, reqs[i].done = true;
      break;
    }
    bool all_done = true;
    for (auto& r : reqs) {
      if (!r.done) finish_request(r, source);
      all_done = all_done && r.done;
    }
    if (all_done) break;
  }
  for (size_t i = 0; i < reqs.size(); ++i) {
    if (!reqs[i].done) reqs[i].result.reason = "frame count changed between decoding passes";
    out[i] = std::move(reqs[i].result);
  }
  return out;
}

}  // namespace

std::vector<int> sample_frame_indices(int available, int n) {
  EPISODIC_CHECK(n >= 1 && available >= n, "cannot sample " << n << " frames from " << available);
  std::vector<int> idx(n);
  if (n == 1) {
    idx[0] = (available - 1) / 2;
    return idx;
  }
  const long long span = available - 1, den = n - 1;
  for (int i = 0; i < n; ++i) idx[i] = static_cast<int>((i * span * 2 + den) / (2 * den));
  return idx;
}

std::optional<std::string> open_video_capture(const fs::path& source, cv::VideoCapture& cap) {
  static std::once_flag quiet_ffmpeg;
  std::call_once(quiet_ffmpeg, [] { ::setenv("OPENCV_FFMPEG_LOGLEVEL", "0", 0); });
  try {
    cap.open(source.string(), cv::CAP_FFMPEG);
  } catch (const cv::Exception& e) {
    return std::string(e.what());
  }
  if (!cap.isOpened()) return std::string("not a video that FFmpeg can open");
  return std::nullopt;
}

bool grab_frame(cv::VideoCapture& cap) {
  try {
    return cap.grab();
  } catch (const cv::Exception&) {
    return false;
  }
}

bool is_video_file(const fs::path& path) {
  static const std::set<std::string> kVideo = {".mp4", ".webm", ".avi",  ".mkv", ".mov",
                                               ".m4v", ".mpg",  ".mpeg", ".ogv", ".flv"};
  return kVideo.count(to_lower(path.extension().string())) > 0;
}

std::vector<fs::path> list_frame_images(const fs::path& dir) {
  struct Item {
    bool has_number;
    unsigned long long number;
    std::string name;
    fs::path path;
  };
  std::vector<Item> items;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (!e.is_regular_file() || !is_image_file(e.path())) continue;
    std::string stem = e.path().stem().string();
    // The last run of digits in the name orders the frames (00002 < 00010).
    int end = static_cast<int>(stem.size()) - 1;
    while (end >= 0 && !std::isdigit(static_cast<unsigned char>(stem[end]))) --end;
    Item it{false, 0, e.path().filename().string(), e.path()};
    if (end >= 0) {
      int begin = end;
      while (begin > 0 && std::isdigit(static_cast<unsigned char>(stem[begin - 1]))) --begin;
      std::string digits = stem.substr(begin, std::min(end - begin + 1, 18));
      it.has_number = true;
      it.number = std::stoull(digits);
    }
    items.push_back(std::move(it));
  }
  std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) {
    if (a.has_number != b.has_number) return a.has_number;
    if (a.number != b.number) return a.number < b.number;
    return a.name < b.name;
  });
  std::vector<fs::path> out;
  out.reserve(items.size());
  for (auto& it : items) out.push_back(std::move(it.path));
  return out;
}

bool is_image_file(const fs::path& path) {
  static const std::set<std::string> kImage = {".jpg", ".jpeg", ".png", ".bmp"};
  return kImage.count(to_lower(path.extension().string())) > 0;
}

bool looks_like_clip(const fs::path& path) {
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) return is_video_file(path);
  if (!fs::is_directory(path, ec)) return false;
  for (const auto& e : fs::directory_iterator(path, ec))
    if (e.is_regular_file() && is_image_file(e.path())) return true;
  return false;
}

std::vector<ClipResult> read_clips(const fs::path& source, const std::vector<SampleOptions>& requests) {
  for (const auto& o : requests) check_options(o);
  std::vector<ClipResult> out(requests.size());
  auto fail_all = [&](const std::string& why) {
    for (auto& r : out) r.reason = why;
    return out;
  };
  std::error_code ec;
  if (!fs::exists(source, ec)) return fail_all("missing file");
  if (fs::is_directory(source, ec)) {
    std::vector<fs::path> images;
    try {
      images = list_frame_images(source);
    } catch (const fs::filesystem_error& e) {
      return fail_all(std::string("cannot list folder: ") + e.what());
    }
    if (images.empty()) return fail_all("empty frame folder (no jpg/png images)");
    for (size_t i = 0; i < requests.size(); ++i) out[i] = sample_folder(images, requests[i]);
    return out;
  }
  if (is_image_file(source)) return fail_all("is a single image, not a clip (use read_still)");
  return sample_video(source, requests);
}

Clip read_clip(const fs::path& source, const SampleOptions& opt) {
  auto r = read_clips(source, {opt});
  if (!r[0].clip) throw Error("cannot read clip '" + source.string() + "': " + r[0].reason);
  return std::move(*r[0].clip);
}

cv::Mat fit_frame(const cv::Mat& bgr, int width, int height, bool center_crop) {
  cv::Mat src = bgr;
  if (center_crop) {
    int side = std::min(bgr.cols, bgr.rows);
    src = bgr(cv::Rect((bgr.cols - side) / 2, (bgr.rows - side) / 2, side, side));
  }
  cv::Mat out;
  if (src.cols == width && src.rows == height) {
    out = src.clone();
  } else {
    bool shrink = src.cols >= width && src.rows >= height;
    cv::resize(src, out, cv::Size(width, height), 0, 0, shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
  }
  return out;
}

Clip read_still(const fs::path& image, const SampleOptions& opt) {
  check_options(opt);
  cv::Mat img = cv::imread(image.string(), cv::IMREAD_COLOR);
  if (img.empty()) {
    std::error_code ec;
    throw Error("cannot read image '" + image.string() +
                "': " + (fs::exists(image, ec) ? "not a readable jpg/png/bmp image" : "missing file"));
  }
  Clip c = make_clip(opt);
  cv::Mat fitted = fit(img, opt);
  for (int t = 0; t < opt.frames; ++t) {
    put_frame(c, t, fitted);
    c.source_frame_index[t] = 0;
  }
  return c;
}

}  // namespace episodic

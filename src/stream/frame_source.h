// episodic/stream/frame_source.h — the frames of one long stream, one at a time.
//
// Usage:
//   episodic::StreamOptions opt;  opt.width = opt.height = 64;
//   episodic::FrameSource src("rtsp://192.168.1.7/cam", opt);   // or a file, folder, /dev/video0
//   episodic::StreamFrame f;
//   while (src.next(f, 0.1) != episodic::FrameSource::Next::kEnd) { ... f.t, f.index, f.rgb ... }
//   src.stats().dropped;
//
// Sources (classify()):
//   kFile    a video file (any container FFmpeg reads), read at its own speed:
//            every frame is delivered, the reader waits for the consumer;
//            t is the frame's timestamp in the file (seconds).
//   kFolder  a folder of jpg/png frames in frame order (video/clip.h), at its
//            own speed; t = index / folder_fps.
//   kCamera  /dev/videoN (or N): OpenCV's V4L2 backend, live.
//   kStream  any URL FFmpeg reads (rtsp://, http://, tcp://, ...), a named
//            pipe or a character device, live.
// Live sources are read in real time by a reader thread into a bounded ring
// buffer of `buffer_frames` frames; when the consumer falls behind, the
// oldest frames are dropped and counted (stats().dropped), never queued
// without bound. t is seconds since the first frame (wall clock, steady), so
// it stays monotone across reconnects; epoch_start_s() is that first frame's
// UNIX time. A live source that stops delivering (disconnect, end of a
// stream) is reopened with exponential back-off (backoff_initial_s doubling
// up to backoff_max_s) until it delivers again or reconnect_timeout_s pass
// without a frame; then the stream ends. Files and folders end at their end.
//
// Frames are fitted to width × height as read_clip fits them (optional
// centre square crop, area averaging when shrinking), RGB, so a window of a
// file samples to the same bytes read_clip gives for that segment.
// Frames with t < skip_until_s are decoded but not converted nor delivered
// (resuming). index is the frame's number in the source (files, folders) or
// among the frames received (live, dropped ones included).
// Thread-safety: next() from one thread; stop() and stats() from any.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace episodic {

enum class SourceKind { kFile, kFolder, kCamera, kStream };

/// "file", "folder", "camera", "stream".
const char* source_kind_name(SourceKind k);

struct StreamOptions {
  int width = 128, height = 128;  ///< output frame size (the model's input size)
  bool center_crop = false;       ///< crop the centred square before resizing
  double folder_fps = 12.0;       ///< frame rate of a frame folder
  /// Treat the source as live (real time, ring buffer, reconnects) even when
  /// it is a regular file (e.g. a file still being written).
  bool force_live = false;
  size_t buffer_frames = 64;        ///< ring buffer of a live source
  double reconnect_timeout_s = 20;  ///< live: give up after this long without a frame
  double backoff_initial_s = 0.25, backoff_max_s = 4.0;
  double skip_until_s = 0;  ///< resume: frames before this time are skipped
};

struct StreamFrame {
  double t = 0;              ///< seconds (see above)
  int64_t index = 0;         ///< frame number in the source
  std::vector<uint8_t> rgb;  ///< [H, W, 3] RGB at the options' size
};

struct StreamStats {
  int64_t received = 0;    ///< frames read from the source (skipped ones included)
  int64_t dropped = 0;     ///< frames dropped because the consumer fell behind (live)
  int64_t reconnects = 0;  ///< successful reopenings after a disconnect
  double fps = 0;          ///< the source's nominal frame rate (0 when unknown)
  double duration_s = 0;   ///< a file's duration from its header (0 when unknown or live)
};

class FrameSource {
 public:
  enum class Next { kFrame, kTimeout, kEnd };

  static SourceKind classify(const std::string& source);

  /// Opens the source and starts reading. Throws Error naming the source when
  /// it cannot be opened (a live source after reconnect_timeout_s of tries).
  FrameSource(const std::string& source, const StreamOptions& opt);
  ~FrameSource();
  FrameSource(const FrameSource&) = delete;
  FrameSource& operator=(const FrameSource&) = delete;

  /// The next frame, waiting up to timeout_s. kEnd once the stream has ended
  /// (or stop() was called) and every buffered frame was delivered.
  Next next(StreamFrame& out, double timeout_s);
  /// Ends the stream (reader thread stops); next() then returns kEnd.
  void stop();

  SourceKind kind() const;
  bool live() const;
  /// The source as stored with episodes: an absolute, normal path for files
  /// and folders, the text as given otherwise.
  const std::string& name() const;
  /// UNIX time (seconds) of t = 0 for a live source; 0 for files and folders.
  double epoch_start_s() const;
  StreamStats stats() const;
  /// Why a file stopped early ("" when it ended normally).
  std::string error() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace episodic

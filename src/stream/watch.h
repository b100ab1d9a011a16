// episodic/stream/watch.h — memorise a long video or a live stream, episode by episode.
//
// Usage:
//   episodic::EpisodeEncoder enc = episodic::EpisodeEncoder::load("run/model.pt");
//   episodic::WatchOptions opt;  opt.cut = "surprise";  opt.recall = true;
//   opt.on_episode = [](const episodic::WatchEpisode& e) { ... e.start_s, e.id, e.matches ... };
//   episodic::WatchStats st = episodic::watch("/dev/video0", enc, "robot.db", opt);
//
// The stream (stream/frame_source.h) is cut into episodes (stream/cutters.h):
//   "window"    fixed windows of window_s seconds every stride_s seconds;
//   "surprise"  cuts where the model's predictor decoder is most surprised:
//               every probe_step_s a probe window of window_s seconds centred
//               on t is sampled by the training rule; the encoder reads its
//               first frames_in frames, the predictor decoder predicts the
//               next frames_out, and the surprise at t is the mean squared
//               error of that prediction against the frames that came.
// Each episode [a, b) is sampled by the training rule (the frames_in +
// frames_out frames equally spaced among the stream's frames with
// a <= t < b, as read_clip samples a segment), encoded and stored through
// MemoryStore with its key frames, in the same memory and schema as
// `memorize`: source = the file's absolute path (or the camera/URL as
// given), start_s/end_s = a, b (for a live source: UNIX time), clip_id =
// "<name>@<a>-<b>". Episodes are committed in batches (`batch`; a live
// source commits each batch as soon as it is cut).
//
// Resuming: a file or folder already partly memorised (a run that was
// stopped, or killed with SIGKILL) restarts after its last stored episode;
// an episode already stored (same source and segment, the memorize key) is
// never stored twice. When *opt.stop becomes true (SIGINT/SIGTERM), the
// episodes already cut are committed and watch() returns; an episode still
// being watched is not stored (a file run again continues there).
//
// Recall (opt.recall): each new episode's top matches, from episodes of
// other sources (for a file) or stored before this run (for a live source),
// so that the stream's own last seconds are not the answer. With recall the
// memory's saved alerts (memory/alerts.h; `memory watch-for`) are checked
// too: each newly stored episode against every alert, one dot product each,
// right after its batch commits; the matches are in WatchEpisode::alerts.
// Alerts saved while watch runs are picked up at the next commit.
// Thread-safety: one watch() per EpisodeEncoder; the model runs on the CPU.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "memory/alerts.h"
#include "memory/episode_encoder.h"
#include "memory/key_frames.h"
#include "memory/memory.h"
#include "stream/cutters.h"
#include "stream/frame_source.h"

namespace episodic {

struct WatchOptions {
  std::string cut = "window";  ///< "window" or "surprise"
  double window_s = 3.0;       ///< episode (window) length; the probe length for "surprise"
  double stride_s = 0;         ///< window mode: 0 = half the window
  SurpriseOptions surprise;
  double probe_step_s = 0.25;  ///< surprise mode: seconds between probes
  StreamOptions stream;        ///< width/height/center_crop are set from the model
  bool center_crop = false;
  KeyFrameOptions key_frames;
  int batch = 8;      ///< episodes (probes) encoded together
  std::string label;  ///< label stored with every episode ("" = none)
  std::string robot;  ///< robot or site recording the stream (provenance; "" = unknown)
  bool recall = false;
  RecallOptions recall_options;
  bool progress = true;
  const std::atomic<bool>* stop = nullptr;
  /// Called for every episode cut, stored or already in the memory.
  std::function<void(const struct WatchEpisode&)> on_episode;
  /// Called for every surprise probe (t on the stream axis, error).
  std::function<void(double t, double surprise)> on_probe;
};

struct WatchEpisode {
  std::string source;
  Segment segment;                         ///< on the stream axis (seconds)
  double start_s = 0, end_s = 0;           ///< as stored (UNIX time for a live source)
  int64_t start_frame = 0, end_frame = 0;  ///< frames [start, end) of the source
  int64_t id = -1;                         ///< new episode id; -1 when it was already stored
  std::vector<Match> matches;              ///< with opt.recall
  std::vector<AlertHit> alerts;            ///< with opt.recall: saved alerts this new episode matched
};

struct WatchStats {
  std::string source;   ///< as stored
  int64_t frames = 0;   ///< frames delivered by the source
  int64_t dropped = 0;  ///< frames dropped (live source behind)
  int64_t reconnects = 0;
  int64_t stored = 0, skipped = 0;
  int64_t too_short = 0;  ///< segments with fewer frames than the model reads
  int64_t probes = 0;
  double resumed_from_s = 0;  ///< stream time the run resumed at (0 = start)
  double stream_s = 0;        ///< seconds of stream covered
  double wall_s = 0;
  bool stopped = false;  ///< ended by opt.stop
  std::string error;     ///< why a file ended early ("" = normally)
  /// Seconds of stream per second of wall time (> 1: faster than real time).
  double real_time_factor() const { return wall_s > 0 ? stream_s / wall_s : 0; }
};

WatchStats watch(const std::string& source, EpisodeEncoder& encoder, const std::filesystem::path& memory,
                 const WatchOptions& opt);

/// Surprise of probe clips ([frames_in + frames_out, H, W, 3] each): the MSE
/// of the predictor decoder's frames against the clip's last frames_out, one
/// batch.
std::vector<double> prediction_errors(EpisodeEncoder& encoder, const std::vector<Clip>& clips);

}  // namespace episodic

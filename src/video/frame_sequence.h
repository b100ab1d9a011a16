// episodic/video/frame_sequence.h — every frame of a video, for tracking.
//
// Usage:
//   episodic::ReadFramesOptions opt;   // all frames, longest side <= 320
//   opt.start_s = 2.0; opt.end_s = 6.5;       // optional segment
//   auto seq = episodic::read_all_frames("episode.mp4", opt);
//   // seq.frames[i]: CV_8UC3 BGR, all the same size; time of frame i = i / seq.fps
//
// The model sees 10 sampled frames of an episode (video/clip.h); trajectory
// extraction needs the full frame rate, so this reads every frame (or every
// frame of a segment) with OpenCV, through the same decoding and frame-folder
// order as read_clip (clip.h). Frames are downscaled on reading so that a
// long, large video fits in memory; `scale` says by how much, so a position in
// `frames` times 1/scale is a position in the source video's pixels.
#pragma once

#include <filesystem>
#include <optional>

#include <opencv2/core.hpp>
#include <vector>

namespace episodic {

/// How read_all_frames decodes a source.
struct ReadFramesOptions {
  /// Frames whose longer side exceeds this are downscaled (area filter) to it;
  /// 0 keeps the source size. Tracking at 320 px is accurate and fast.
  int max_side = 320;
  /// Optional segment in seconds (the episode's part of a long video): the
  /// frames whose time t satisfies start_s <= t < end_s, as video/clip.h.
  std::optional<double> start_s, end_s;
  /// Hard cap on the number of frames kept (protects memory on long videos);
  /// frames beyond it are an error, never silently dropped.
  int max_frames = 20000;
  /// Show a progress bar on stderr (util/progress.h) while decoding.
  bool progress = false;
  /// Frame rate assumed for a folder of images, which carries none (20BN v1
  /// frame folders are 12 fps; video/clip.h assumes the same).
  double folder_fps = 12.0;
};

/// Every decoded frame of a video file or image folder.
struct FrameSequence {
  /// CV_8UC3 BGR, all of one size (width x height).
  std::vector<cv::Mat> frames;
  /// Frames per second; the time of frames[i] is start_s + i / fps.
  double fps = 30.0;
  /// Time in seconds of frames[0] in the source (0 unless a segment was read).
  double start_s = 0.0;
  /// Size of the source frames before downscaling.
  int source_width = 0, source_height = 0;
  /// frames' pixels per source pixel (1 when not downscaled, < 1 otherwise).
  double scale = 1.0;
};

/// Reads every frame of a video file (is_video_file, media_files.h) or of a folder
/// of jpg/png/bmp images (in list_frame_images order: by the last number in
/// their names, then by name). Throws episodic::Error naming the source when
/// it is missing, fails to open or decode, holds no frame in the
/// segment, has frames of different sizes, or exceeds `max_frames`.
FrameSequence read_all_frames(const std::filesystem::path& source,
                              const ReadFramesOptions& opt = {});

}  // namespace episodic

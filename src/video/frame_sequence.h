// episodic/video/frame_sequence.h — every frame of a video: for tracking, and
// as a Clip at the model's input size.
//
// Usage:
//   episodic::ReadFramesOptions opt;   // all frames, longest side <= 320
//   opt.start_s = 2.0; opt.end_s = 6.5;       // optional segment
//   auto seq = episodic::read_all_frames("episode.mp4", opt);
//   // seq.frames[i]: CV_8UC3 BGR, all the same size; time of frame i = i / seq.fps
//
//   episodic::ReadFramesOptions m;  m.fit_width = m.fit_height = 64;   // as read_clip fits
//   episodic::Clip all = episodic::to_clip(episodic::read_all_frames("clip.webm", m));  // [T, 64, 64, 3]
//
// The model sees 10 sampled frames of an episode (video/clip.h); trajectory
// extraction needs the full frame rate, so this reads every frame (or every
// frame of a segment) with OpenCV, through the same decoding and frame-folder
// order as read_clip (clip.h). Frames are downscaled on reading so that a
// long, large video fits in memory; `scale` says by how much, so a position in
// `frames` times 1/scale is a position in the source video's pixels. With
// fit_width / fit_height the frames are fitted to that size instead, exactly
// as read_clip fits its sampled frames (the same pixels for the same frame).
// This is the project's one reader of every frame; read_clip (clip.h) is the
// one sampler. Thread-safe (no shared state).
#pragma once

#include <filesystem>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "video/clip.h"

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
  /// When both are > 0: every frame fitted to fit_width × fit_height the way
  /// read_clip fits frames (SampleOptions::width / height / center_crop),
  /// instead of max_side; frames may then differ in size in the source, and
  /// `scale` stays 1 (the fit is not a uniform scale).
  int fit_width = 0, fit_height = 0;
  bool fit_center_crop = false;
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
  /// Index of frames[0] among the source's decoded frames (frames[i] is
  /// decoded frame first_index + i; 0 unless a segment was read).
  int first_index = 0;
};

/// Reads every frame of a video file (is_video_file, media_files.h) or of a folder
/// of jpg/png/bmp images (in list_frame_images order: by the last number in
/// their names, then by name). Throws episodic::Error naming the source when
/// it is missing, fails to open or decode, holds no frame in the
/// segment, has frames of different sizes (unless fitted), or exceeds `max_frames`.
FrameSequence read_all_frames(const std::filesystem::path& source, const ReadFramesOptions& opt = {});

/// A frame fitted to width × height the way read_clip fits its sampled frames
/// (and FrameSource its stream frames): the largest centred square first when
/// center_crop, then an area resize when shrinking, linear when growing. BGR
/// in (1 or 3 channels), a new image of the same type at the output size out.
cv::Mat fit_frame(const cv::Mat& bgr, int width, int height, bool center_crop = false);

/// The frames as a Clip (RGB, [T, H, W, 3]; source_frame_index first_index + t),
/// typically of a sequence read with fit_width / fit_height: every frame of a
/// clip at the model's input size. Precondition: at least one frame.
Clip to_clip(const FrameSequence& seq);

}  // namespace episodic

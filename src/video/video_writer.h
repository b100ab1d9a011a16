// episodic/video/video_writer.h — writes a Clip as a video file.
//
// Usage:
//   episodic::Clip clip = ...;                        // [T, H, W, 3] RGB
//   episodic::write_video("out/123.webm", clip, 12.0);  // VP9 WebM
//
// The container and codec follow the extension: .webm → VP9, .mp4/.mov/.mkv →
// H.264 (yuv420p; odd sizes are padded by one pixel), .avi → MJPEG. Frames are
// piped as raw RGB to the `ffmpeg` binary (a listed dependency), which gives
// control over quality and keeps encoder chatter off the terminal.
// The file is written under a temporary name and renamed; on failure nothing
// is left at `path`. Thread-safe (each call runs its own encoder process).
// The first call sets SIGPIPE to ignored, so that an encoder that dies
// mid-stream gives an Error instead of ending the process.
#pragma once

#include <filesystem>

#include "video/clip.h"

namespace episodic {

struct VideoWriteOptions {
  /// Frames per second stored in the container.
  double fps = 12.0;
  /// Constant-quality level: lower is better and larger (VP9 0–63, H.264 0–51).
  int crf = 30;
  /// Encoder threads inside the ffmpeg process (1 keeps output deterministic).
  int threads = 1;
};

/// Encodes `clip` to `path`. Throws episodic::Error naming the file and the
/// encoder's message when ffmpeg is missing or fails.
void write_video(const std::filesystem::path& path, const Clip& clip,
                 const VideoWriteOptions& opt = {});

/// Path of the ffmpeg binary used (from $EPISODIC_FFMPEG, else `ffmpeg` on PATH).
std::string ffmpeg_binary();

}  // namespace episodic

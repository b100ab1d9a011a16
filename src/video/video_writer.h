// episodic/video/video_writer.h — writes a Clip as a video file.
//
// Usage:
//   episodic::Clip clip = ...;                        // [T, H, W, 3] RGB
//   episodic::write_video("out/123.webm", clip, 12.0);  // VP9 WebM
//
// The container and codec follow the extension: .webm → VP9, .mp4/.mov/.mkv →
// H.264 (yuv420p, even width and height), .avi → MJPEG. Encoding runs in
// process with FFmpeg's libraries (libavformat/libavcodec), the same FFmpeg
// OpenCV decodes with. The file is written under a temporary name and
// renamed; on failure nothing is left at `path`. Thread-safe (each call has
// its own encoder). The first call sets FFmpeg's log level to errors only.
#pragma once

#include <filesystem>

#include "video/clip.h"

namespace episodic {

struct VideoWriteOptions {
  /// Frames per second stored in the container.
  double fps = 12.0;
  /// Constant-quality level: lower is better and larger (VP9 0–63, H.264 0–51).
  int crf = 30;
  /// Encoder threads (1 keeps the output bytes deterministic).
  int threads = 1;
};

/// Encodes `clip` ([T, H, W, 3] RGB) to `path`. Throws episodic::Error naming
/// the file and FFmpeg's message when the encoder is missing or fails.
void write_video(const std::filesystem::path& path, const Clip& clip, const VideoWriteOptions& opt = {});

/// The ffmpeg command-line tool, for benchmarks and tests that compare with it
/// or need a stream it makes ($EPISODIC_FFMPEG, else `ffmpeg` on PATH).
std::string ffmpeg_binary();

}  // namespace episodic

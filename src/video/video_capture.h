// episodic/video/video_capture.h — internal to video/: opening a video with
// FFmpeg the one way both readers (read_clip.cc, frame_sequence.cc) do.
//
// Usage:
//   cv::VideoCapture cap;
//   if (auto why = episodic::open_video_capture(path, cap)) throw Error(*why);
//   while (episodic::grab_frame(cap)) { ... cap.retrieve(frame) ... }
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include <opencv2/videoio.hpp>

namespace episodic {

/// Opens `source` with OpenCV's FFmpeg backend. FFmpeg's own messages about a
/// damaged file duplicate the error the caller reports, so they are kept off
/// the terminal unless the user set OPENCV_FFMPEG_LOGLEVEL. Returns nothing
/// on success, else why: OpenCV's exception text or "not a video that FFmpeg
/// can open".
std::optional<std::string> open_video_capture(const std::filesystem::path& source, cv::VideoCapture& cap);

/// cap.grab(), with an OpenCV exception (a damaged packet) read as the end.
bool grab_frame(cv::VideoCapture& cap);

}  // namespace episodic

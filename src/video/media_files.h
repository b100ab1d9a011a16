// episodic/video/media_files.h — which files are videos and frames, and the
// order of the frames in a folder: one list for the whole project.
//
// Usage:
//   if (episodic::is_video_file(p)) ...                  // .mp4, .webm, ... (any case)
//   for (const auto& f : episodic::list_frame_images(dir)) ...   // frame order
//
// read_clip and read_all_frames (video/), the dataset layouts (data/) and the
// robot's episode reader all decide with these; is_image_file (clip.h) is the
// one list of image extensions. Pure functions of the paths; thread-safe.
#pragma once

#include <filesystem>
#include <vector>

#include "video/clip.h"

namespace episodic {

/// True for a path with a video container extension (mp4, webm, avi, mkv,
/// mov, m4v, mpg, mpeg, ogv, flv; any case).
bool is_video_file(const std::filesystem::path& path);

/// The images (is_image_file) directly in `dir`, in frame order: by the last
/// run of digits in the file name (cam1_frame2 < cam1_frame10), names without
/// digits after those with, ties by name. Throws std::filesystem::filesystem_error
/// when `dir` cannot be listed.
std::vector<std::filesystem::path> list_frame_images(const std::filesystem::path& dir);

}  // namespace episodic

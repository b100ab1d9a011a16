// episodic/video/all_frames.h — every frame of a clip, and the frames of a frame folder.
//
// Usage:
//   episodic::SampleOptions s;  s.width = s.height = 64;
//   episodic::Clip all = episodic::read_every_frame("clip.webm", s);   // [T, 64, 64, 3]
//   std::vector<std::filesystem::path> f = episodic::list_frame_images("frames/");
//
// Both follow read_clip (video/clip.h): the same decoding, timestamps, frame
// order and fitting to the output size. Torch-free.
#pragma once

#include <filesystem>
#include <vector>

#include "video/clip.h"
#include "video/media_files.h"  // list_frame_images

namespace episodic {

/// Every frame of a video file or frame folder (or of the segment
/// opt.start_s..opt.end_s), fitted to the output size as read_clip fits them
/// (opt.frames is ignored): [T, H, W, 3], source_frame_index the decoded
/// index. For short clips: the whole clip is held in memory. Throws
/// episodic::Error naming the source.
Clip read_every_frame(const std::filesystem::path& source, const SampleOptions& opt);


}  // namespace episodic

// episodic/video/clip.h — a sampled clip in memory, and how to read one.
//
// Usage:
//   episodic::SampleOptions opt;          // 10 frames, 128x128, whole clip
//   opt.start_s = 12.5; opt.end_s = 20.0; // optional segment (ActivityNet)
//   episodic::Clip clip = episodic::read_clip("video.webm", opt);
//   const uint8_t* f0 = clip.frame(0);    // H*W*3 bytes, RGB
//
// A Clip is the project's one in-memory frame type below the model: uint8 RGB,
// frames stored contiguously as [T, H, W, 3] (channel last, the layout video
// decoders and image files use). The model side converts it to a float tensor
// [T, C, H, W] in [0,1] (model/clip_tensor.h).
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace episodic {

struct Clip {
  int frames = 0;  ///< T
  int height = 0;  ///< H
  int width = 0;   ///< W
  /// [T, H, W, 3] RGB, row-major, size T*H*W*3.
  std::vector<uint8_t> rgb;
  /// Index of each sampled frame in the decoded source (for tests and
  /// provenance), size T.
  std::vector<int> source_frame_index;

  size_t frame_bytes() const { return static_cast<size_t>(height) * width * 3; }
  const uint8_t* frame(int t) const { return rgb.data() + frame_bytes() * t; }
  uint8_t* frame(int t) { return rgb.data() + frame_bytes() * t; }
};

/// How frames are picked from a source and resized.
struct SampleOptions {
  /// Number of frames sampled equally spaced over the clip or segment.
  int frames = 10;
  /// Output size; the model's input size.
  int height = 128;
  int width = 128;
  /// Crop the largest centred square before resizing (the original did this
  /// for 20BN). Default off: the whole frame is resized.
  bool center_crop = false;
  /// Optional segment in seconds; frames are sampled inside it only.
  std::optional<double> start_s, end_s;
};

/// Reads a video file (mp4/webm/avi/mkv/mov) or a folder of jpg/png frames
/// (sorted numerically) and samples `opt.frames` frames equally spaced.
/// Decodes the source at most once. Throws episodic::Error naming the source
/// and the problem (missing, fails to decode, fewer frames than needed, empty
/// folder, unreadable image).
Clip read_clip(const std::filesystem::path& source, const SampleOptions& opt);

/// Reads one still image and repeats it `opt.frames` times (the paper's
/// static-scene query). Throws episodic::Error naming the file.
Clip read_still(const std::filesystem::path& image, const SampleOptions& opt);

/// True for a path that read_clip accepts by its form (video extension or a
/// folder holding images); does not decode.
bool looks_like_clip(const std::filesystem::path& path);
/// True for a path with an image extension (jpg, jpeg, png, bmp).
bool is_image_file(const std::filesystem::path& path);

}  // namespace episodic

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

#include <cstddef>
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
  /// Optional segment in seconds; frames are sampled inside it only (frames
  /// whose timestamp t satisfies start_s <= t < end_s). An end past the end
  /// of the video is clamped.
  std::optional<double> start_s, end_s;
  /// Frame rate assumed for a folder of frames when a segment is given (a
  /// folder has no timestamps; 20BN v1 is 12 fps).
  double frame_folder_fps = 12.0;
  /// Memory for frames held while decoding a video (per request). Up to this
  /// many bytes every decoded frame is kept as decoded, and only the picked
  /// ones are resized at the end (exact whatever the container claims); past
  /// it, only frames that a frame count within a window around the
  /// container's estimate would pick are kept, resized. Larger = fewer second
  /// passes for long videos with a wrong frame count; smaller = less memory.
  size_t decode_memory_bytes = size_t{64} << 20;
};

/// The frame indices (0-based, into the `available` frames of a clip or
/// segment) that sampling picks: `n` equally spaced indices from the first to
/// the last frame, idx_i = round(i * (available - 1) / (n - 1)); for n = 1 the
/// middle frame. Precondition: 1 <= n <= available.
std::vector<int> sample_frame_indices(int available, int n);

/// The outcome of one sampling request of read_clips: a clip, or the reason
/// it cannot be sampled.
struct ClipResult {
  std::optional<Clip> clip;
  /// Why there is no clip: "missing file", "fails to decode: ...", "fewer
  /// frames than needed: has 7, needs 10", "empty frame folder", "unreadable
  /// image '00003.jpg'", "segment [a, b] s has no frames (outside the video?)".
  std::string reason;
  /// Decoding passes made over a video for this request: 1, or 2 when the
  /// frames outgrew decode_memory_bytes and the container's frame count was
  /// far off (0 for frame folders).
  int passes = 0;
};

/// Reads a video file (mp4/webm/avi/mkv/mov) or a folder of jpg/png frames
/// (sorted numerically) and samples `opt.frames` frames equally spaced.
/// Videos are decoded with FFmpeg's libraries directly, converting and
/// resizing only the frames kept; a segment that starts after 2 s is reached
/// by seeking to the key frame before it. Frame folders use OpenCV.
/// Decodes the source once: decoded frames are counted as they come (the
/// frame count a container reports is only used as a hint, it is often
/// wrong) and only candidate frames are kept, resized to the output size.
/// A second pass happens only for a long video whose reported frame count is
/// off by more than a quarter (docs/datasets.md, "Frame sampling"). Throws episodic::Error naming the source
/// and the problem (missing, fails to decode, fewer frames than needed, empty
/// folder, unreadable image).
Clip read_clip(const std::filesystem::path& source, const SampleOptions& opt);

/// Samples several requests (typically several segments of one long video,
/// each with its own options) from one source in a single decoding pass.
/// Never throws for a bad source: each result carries the clip or the reason.
/// Throws episodic::Error only for invalid options (frames < 1, size < 1).
std::vector<ClipResult> read_clips(const std::filesystem::path& source,
                                   const std::vector<SampleOptions>& requests);

/// Reads one still image and repeats it `opt.frames` times (the paper's
/// static-scene query). Throws episodic::Error naming the file.
Clip read_still(const std::filesystem::path& image, const SampleOptions& opt);

/// True for a path that read_clip accepts by its form (video extension or a
/// folder holding images); does not decode.
bool looks_like_clip(const std::filesystem::path& path);
/// True for a path with an image extension (jpg, jpeg, png, bmp).
bool is_image_file(const std::filesystem::path& path);

}  // namespace episodic

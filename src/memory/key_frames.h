// episodic/memory/key_frames.h — small pictures of episodes, and picture sheets.
//
// Usage:
//   std::vector<episodic::KeyFrame> kf = episodic::make_key_frames(clip, {});
//   episodic::Clip img = episodic::decode_key_frame(kf[0], "episode 7");
//   episodic::write_sheet("recall.png", {{"query", query_clip}, {"#1 wave 0.93", c}}, 96);
//
// Key frames let a memory show an episode without its source video: a few
// frames of the sampled clip, downscaled (longer side <= max_side) and
// encoded as JPEG or PNG. Torch-free (OpenCV imgcodecs).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "memory/memory_store.h"
#include "video/clip.h"

namespace episodic {

struct KeyFrameOptions {
  /// Frames kept, equally spaced over the clip (first and last included).
  int count = 3;
  /// Longer side of a stored key frame in pixels (never upscaled).
  int max_side = 96;
  /// "jpg" (small) or "png" (lossless).
  std::string format = "jpg";
  int jpeg_quality = 85;
};

/// clip: [T, H, W, 3] RGB → up to opt.count encoded frames.
std::vector<KeyFrame> make_key_frames(const Clip& clip, const KeyFrameOptions& opt);

/// Decodes one key frame into a one-frame Clip (RGB). Throws Error naming
/// `context` when the bytes are not an image.
Clip decode_key_frame(const KeyFrame& frame, const std::string& context);

/// One row of a picture sheet: a caption and its frames (any sizes).
struct SheetRow {
  std::string caption;
  Clip frames;
};

/// Writes rows of frames, each scaled to `tile_height` pixels high, with the
/// caption (lines split on '\n') left of each row, as one PNG (atomic write;
/// drawn by viz::render_image_grid). Throws Error naming
/// the file.
void write_sheet(const std::filesystem::path& path, const std::vector<SheetRow>& rows, int tile_height = 96);

/// Appends frames of `more` (resized to `into`'s size) to `into`.
void append_frames(Clip& into, const Clip& more);

}  // namespace episodic

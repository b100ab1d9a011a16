// episodic/testing/clips.h — tiny synthetic clips and the files made from
// them, for tests.
//
// Usage (in a gtest):
//   episodic::Clip c = episodic::testing::flat_clip(12, 16, 16, /*seed=*/3);
//   episodic::testing::write_frame_folder(dir / "clip", c);   // 00001.jpg, ...
//   episodic::write_video(dir / "clip.webm", c, 12.0);         // video/video_writer.h
//
// Frame t of flat_clip is one flat colour that encodes t, so a test can tell
// which source frame a sampled frame is. Component-specific sets built on
// clips live beside their component (eval/test_clips.h: a labelled ClipSet;
// train/test_clips.h: a training source; robot/test_scene.h: scenes with a
// moving object). Test-only (library episodic_testing).
#pragma once

#include <filesystem>
#include <fstream>
#include <string>

#include "testing/temp_dir.h"
#include "video/clip.h"
#include "video/video_writer.h"

namespace episodic::testing {

/// A clip whose frame t is flat: R = (8t + seed) % 256, G = 100, B = 40 + seed % 100.
inline Clip flat_clip(int frames, int h = 16, int w = 16, int seed = 0) {
  Clip c;
  c.frames = frames, c.height = h, c.width = w;
  c.rgb.resize(c.frame_bytes() * frames);
  for (int t = 0; t < frames; ++t)
    for (int i = 0; i < h * w; ++i) {
      c.frame(t)[3 * i] = static_cast<uint8_t>((8 * t + seed) % 256);
      c.frame(t)[3 * i + 1] = 100;
      c.frame(t)[3 * i + 2] = static_cast<uint8_t>(40 + seed % 100);
    }
  return c;
}

/// Writes `text` to `p` (binary), creating its folder.
inline void write_text(const std::filesystem::path& p, const std::string& text) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

/// Writes the clip as a frame folder of JPEG images 00001.jpg, 00002.jpg, ...
void write_frame_folder(const std::filesystem::path& dir, const Clip& clip);

}  // namespace episodic::testing

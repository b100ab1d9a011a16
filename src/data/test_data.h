// episodic/data/test_data.h — test-only helpers: temporary folders and tiny
// real video files for the dataset and cache tests.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "video/clip.h"
#include "video/video_writer.h"

namespace episodic::testing {

/// The per-process folder all test folders live in; removed at exit.
inline std::filesystem::path temp_root() {
  return std::filesystem::temp_directory_path() / ("episodic_data_test_" + std::to_string(::getpid()));
}
struct TempRootRemover {
  ~TempRootRemover() {
    std::error_code ec;
    std::filesystem::remove_all(temp_root(), ec);
  }
};
inline TempRootRemover temp_root_remover;

/// A fresh empty folder under the system temp folder, unique per process.
inline std::filesystem::path temp_dir(const std::string& name) {
  auto d = temp_root() / name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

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

inline void write_text(const std::filesystem::path& p, const std::string& text) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

/// Writes a frame folder of `frames` PNG images 00001.png, 00002.png, ...
void write_frame_folder(const std::filesystem::path& dir, const Clip& clip);

}  // namespace episodic::testing

// episodic/data/synth_long.h — long videos of synthetic actions back to back, with their true boundaries.
//
// Usage:
//   episodic::SynthLongOptions opt;  opt.out = "data/long";  opt.clips = 20;
//   auto s = episodic::write_synth_long(opt);
//   // data/long/long-000.webm, data/long/long-000.csv, ...
//
// Each video is `clips` clips of data/synth.h rendered one after the other
// (classes drawn from the seed, appearance families of `split`), so its true
// episode boundaries are known. The sidecar CSV beside each video has one
// row per clip:
//   clip,class_index,label,start_s,end_s,start_frame,end_frame
// with frames [start_frame, end_frame) and seconds = frames / fps. Pure
// function of the options; files are written atomically. No torch.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace episodic {

struct SynthLongOptions {
  std::filesystem::path out;  ///< folder (created)
  int clips = 10;             ///< clips per video
  int videos = 1;
  uint64_t seed = 1;
  int width = 128, height = 128;
  int min_frames = 24, max_frames = 48;  ///< length of each clip
  double fps = 12.0;
  std::string split = "validation";  ///< appearance families (data/synth.h)
};

struct SynthLongClip {
  std::string clip;
  int class_index = 0;
  std::string label;
  double start_s = 0, end_s = 0;
  int64_t start_frame = 0, end_frame = 0;
};

struct SynthLongSummary {
  std::vector<std::filesystem::path> videos;  ///< the .webm files
  int64_t clips = 0;
  double seconds = 0;  ///< total length
};

SynthLongSummary write_synth_long(const SynthLongOptions& opt);

/// Reads a sidecar CSV (the format above). Throws Error naming the file and
/// line for anything else.
std::vector<SynthLongClip> read_synth_long_csv(const std::filesystem::path& csv);

}  // namespace episodic

#include "data/synth_long.h"

#include <cstdio>
#include <fstream>
#include <sstream>

#include "data/synth.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/progress.h"
#include "video/video_writer.h"

namespace episodic {
namespace fs = std::filesystem;

namespace {
uint64_t mix(uint64_t a, uint64_t b) {
  uint64_t x = a * 0x9E3779B97F4A7C15ull + b + 0x632BE59BD9B4E5Bull;
  x ^= x >> 31;
  x *= 0xBF58476D1CE4E5B9ull;
  return x ^ (x >> 29);
}
}  // namespace

SynthLongSummary write_synth_long(const SynthLongOptions& opt) {
  if (opt.clips < 1 || opt.videos < 1) throw Error("--long needs at least 1 clip and 1 video");
  if (opt.out.empty()) throw Error("--out is required");
  std::error_code ec;
  fs::create_directories(opt.out, ec);
  if (ec) throw Error("cannot create '" + opt.out.string() + "': " + ec.message());
  const auto& classes = synth_classes();
  SynthLongSummary sum;
  Progress bar("synth long", static_cast<int64_t>(opt.clips) * opt.videos, "clips");
  for (int v = 0; v < opt.videos; ++v) {
    char stem[32];
    std::snprintf(stem, sizeof stem, "long-%03d", v);
    Clip video;
    video.height = opt.height;
    video.width = opt.width;
    std::ostringstream csv;
    csv << "clip,class_index,label,start_s,end_s,start_frame,end_frame\n";
    for (int i = 0; i < opt.clips; ++i) {
      const uint64_t seed = mix(mix(opt.seed, 7000 + static_cast<uint64_t>(v)), static_cast<uint64_t>(i));
      SynthClipSpec spec;
      spec.class_index = static_cast<int>(seed % classes.size());
      spec.seed = mix(seed, 1);
      spec.split = opt.split;
      spec.width = opt.width;
      spec.height = opt.height;
      spec.min_frames = opt.min_frames;
      spec.max_frames = opt.max_frames;
      const SynthClip s = render_synth_clip(spec);
      const int64_t a = video.frames, b = a + s.video.frames;
      video.rgb.insert(video.rgb.end(), s.video.rgb.begin(), s.video.rgb.end());
      for (int t = 0; t < s.video.frames; ++t) video.source_frame_index.push_back(static_cast<int>(a + t));
      video.frames = static_cast<int>(b);
      char row[512];
      std::snprintf(row, sizeof row, "%s-%03d,%d,\"%s\",%.6f,%.6f,%lld,%lld\n", stem, i, spec.class_index,
                    s.class_name.c_str(), static_cast<double>(a) / opt.fps, static_cast<double>(b) / opt.fps,
                    static_cast<long long>(a), static_cast<long long>(b));
      csv << row;
      ++sum.clips;
      bar.advance(1);
    }
    VideoWriteOptions w;
    w.fps = opt.fps;
    const fs::path file = opt.out / (std::string(stem) + ".webm");
    write_video(file, video, w);
    write_file_atomic(opt.out / (std::string(stem) + ".csv"), csv.str());
    sum.videos.push_back(file);
    sum.seconds += video.frames / opt.fps;
  }
  bar.finish();
  return sum;
}

std::vector<SynthLongClip> read_synth_long_csv(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw Error("cannot read boundaries file '" + path.string() + "'");
  std::vector<SynthLongClip> out;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (n == 1) {
      if (line.rfind("clip,class_index,label,start_s,end_s", 0) != 0)
        throw Error("'" + path.string() + "' is not a boundaries file (header '" + line + "')");
      continue;
    }
    if (line.empty()) continue;
    // clip,class_index,"label",start_s,end_s,start_frame,end_frame (the label may hold commas)
    const size_t q1 = line.find('"'), q2 = line.rfind('"');
    SynthLongClip c;
    long long sf = 0, ef = 0;
    char clip[256] = {};
    if (q1 == std::string::npos || q2 <= q1 ||
        std::sscanf(line.c_str(), "%255[^,],%d,", clip, &c.class_index) != 2 ||
        std::sscanf(line.c_str() + q2 + 1, ",%lf,%lf,%lld,%lld", &c.start_s, &c.end_s, &sf, &ef) != 4 ||
        !(c.end_s > c.start_s))
      throw Error("'" + path.string() + "' line " + std::to_string(n) +
                  ": expected clip,class_index,\"label\",start_s,end_s,start_frame,end_frame, got '" + line +
                  "'");
    c.clip = clip;
    c.label = line.substr(q1 + 1, q2 - q1 - 1);
    c.start_frame = sf;
    c.end_frame = ef;
    out.push_back(c);
  }
  if (out.empty()) throw Error("boundaries file '" + path.string() + "' has no clip");
  return out;
}

}  // namespace episodic

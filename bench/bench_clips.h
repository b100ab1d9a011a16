// The benches' test clips: 240p WebM like 20BN v2 (426x240, 12 fps, VP9,
// 24..60 frames), made once with ffmpeg's test source and reused.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "util/error.h"
#include "video/video_writer.h"

namespace episodic::bench {

struct BenchClip {
  std::filesystem::path path;
  int frames = 0;
};

/// `clips` clips in `dir` (created; clips already there are kept). Throws
/// Error naming the clip when ffmpeg cannot make it.
inline std::vector<BenchClip> make_bench_clips(const std::filesystem::path& dir, int clips) {
  std::filesystem::create_directories(dir);
  const std::string ff = ffmpeg_binary();
  std::vector<BenchClip> out;
  for (int i = 0; i < clips; ++i) {
    const int frames = 24 + (i * 13) % 37;  // 24..60 frames
    const std::filesystem::path p = dir /
                                    ("clip" + std::to_string(i) + "_" + std::to_string(frames) + ".webm");
    if (!std::filesystem::exists(p)) {
      const std::string cmd =
          ff +
          " -nostdin -loglevel error -y -f lavfi -i \"testsrc2=size=426x240:rate=12,noise=alls=12:allf=t\" "
          "-frames:v " +
          std::to_string(frames) +
          " -c:v libvpx-vp9 -b:v 0 -crf 34 -deadline realtime -cpu-used 8 -pix_fmt yuv420p '" + p.string() +
          ".tmp.webm' && mv '" + p.string() + ".tmp.webm' '" + p.string() + "'";
      if (std::system(cmd.c_str()) != 0) throw Error("could not make " + p.string() + " with " + ff);
    }
    out.push_back({p, frames});
  }
  return out;
}

}  // namespace episodic::bench

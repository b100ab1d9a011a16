// memorize_bench — clips/s of `memorize` beside decoding alone and encoding
// alone, on the same clips, in one run.
//
//   build/bench/memorize_bench [--clips 48] [--preset small-32] [--batch 16] [--dir /tmp/...]
//
// Makes its own 240p WebM clips (VP9, 12 fps, 2-5 s, like 20BN v2) with the
// ffmpeg tool and a model of the preset (random weights: the speed does not
// depend on training), then times:
//   * decode alone: read_clip of every clip (the model's sampling), one thread;
//   * encode alone: the encoder on the decoded clips, in batches;
//   * decode then encode, one after the other (their sum: what memorize
//     costs without overlap);
//   * memorize: the command's pipeline into a new SQLite memory (decoding on a
//     thread while the model encodes the previous batch; key frames and the
//     database writes included);
//   * memory reencode of that memory with a second model of the preset into
//     a new memory (the same clips read again from their sources).
// The ideal for the overlap is max(decode, encode); the table gives memorize's
// time against it and against the sum.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "bench_clips.h"
#include "memory/episode_encoder.h"
#include "memory/memorize.h"
#include "memory/reencode.h"
#include "util/error.h"
#include "video/clip.h"
#include "video/video_writer.h"
#include "util/memory_tuning.h"

namespace fs = std::filesystem;
using namespace episodic;

namespace {
double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

int main(int argc, char** argv) {
  episodic::keep_freed_memory_for_reuse();  // as the episodic tool runs (util/memory_tuning.h)
  int clips = 48, batch = 16;
  std::string preset_name = "small-32";
  fs::path dir = fs::temp_directory_path() / "episodic_memorize_bench";
  for (int i = 1; i + 1 < argc; i += 2) {
    std::string a = argv[i];
    if (a == "--clips") clips = std::atoi(argv[i + 1]);
    else if (a == "--batch") batch = std::max(1, std::atoi(argv[i + 1]));
    else if (a == "--preset") preset_name = argv[i + 1];
    else if (a == "--dir") dir = argv[i + 1];
    else {
      std::fprintf(stderr, "usage: memorize_bench [--clips N] [--preset P] [--batch B] [--dir D]\n");
      return 2;
    }
  }
  try {
    std::vector<fs::path> files;
    for (const auto& c : bench::make_bench_clips(dir / "clips", clips)) files.push_back(c.path);
    torch::manual_seed(1);
    EpisodeEncoder enc(CompositeModel(preset(preset_name)), dir / "untrained.pt");
    const SampleOptions so = enc.sample_options();
    std::vector<Clip> decoded;
    read_clip(files[0], so);  // warm the page cache and the libraries
    const double t0 = now_s();
    for (const auto& f : files) decoded.push_back(read_clip(f, so));
    const double t_decode = now_s() - t0;
    enc.encode(std::vector<Clip>(decoded.begin(), decoded.begin() + std::min<size_t>(2, decoded.size())));
    const double t1 = now_s();
    for (size_t b = 0; b < decoded.size(); b += static_cast<size_t>(batch))
      enc.encode(
          std::vector<Clip>(decoded.begin() + b, decoded.begin() + std::min(decoded.size(), b + batch)));
    const double t_encode = now_s() - t1;
    const fs::path db = dir / "bench.db";
    fs::remove(db);
    fs::remove(db.string() + "-wal");
    fs::remove(db.string() + "-shm");
    MemorizeOptions mo;
    mo.batch_size = batch;
    mo.progress = false;
    const double t2 = now_s();
    MemorizeStats st = memorize({dir / "clips"}, enc, db, mo);
    const double t_mem = now_s() - t2;
    if (st.stored != clips)
      throw Error("memorize stored " + std::to_string(st.stored) + " of " + std::to_string(clips) + " clips");
    // memory reencode of that memory with another model of the preset: the
    // same clips read again from their sources, into a new memory.
    torch::manual_seed(2);
    EpisodeEncoder enc2(CompositeModel(preset(preset_name)), dir / "untrained-2.pt");
    const fs::path db2 = dir / "bench-2.db";
    for (const char* side : {"", "-wal", "-shm"}) fs::remove(db2.string() + side);
    ReencodeOptions ro;
    ro.out = db2.string();
    ro.batch_size = batch;
    ro.progress = false;
    const double t3 = now_s();
    const ReencodeStats rs = reencode(db.string(), enc2, ro);
    const double t_re = now_s() - t3;
    if (rs.encoded != clips)
      throw Error("reencode encoded " + std::to_string(rs.encoded) + " of " + std::to_string(clips) +
                  " clips");

    std::printf("memorize_bench: %d WebM clips 426x240 VP9, preset %s, batch %d, %u hardware threads\n",
                clips, preset_name.c_str(), batch, std::thread::hardware_concurrency());
    if (FILE* f = std::fopen("/proc/loadavg", "r")) {
      char buf[128] = {};
      if (std::fgets(buf, sizeof(buf), f)) std::printf("load average: %s", buf);
      std::fclose(f);
    }
    const double ideal = std::max(t_decode, t_encode), sum = t_decode + t_encode;
    std::printf("\n| what | seconds | clips/s | memorize time / this |\n|---|--:|--:|--:|\n");
    auto row = [&](const char* what, double s) {
      std::printf("| %s | %.2f | %.1f | %.2fx |\n", what, s, clips / s, t_mem / s);
    };
    row("decode alone (read_clip, 1 thread)", t_decode);
    row("encode alone (model, batches)", t_encode);
    row("decode then encode (sum, no overlap)", sum);
    row("ideal overlap: max(decode, encode)", ideal);
    row("memorize (decode overlapped; key frames, SQLite)", t_mem);
    row("memory reencode (same clips, another model)", t_re);
    std::printf("\nreencode / memorize: %.2fx (target <= 1.1x)\n", t_re / t_mem);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "memorize_bench: error: %s\n", e.what());
    return 1;
  }
  return 0;
}

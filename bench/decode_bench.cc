// decode_bench — clip decoding + sampling throughput beside `ffmpeg -f null`.
//
//   build/bench/decode_bench [--clips 48] [--threads 0] [--rounds 3] [--dir /tmp/...] [--only TEXT]
//
// Makes its own 240p WebM (VP9, 12 fps, 2-5 s, like 20BN-something-something
// v2) with the ffmpeg tool, then times on the same files, in one run:
//   * episodic read_clip: decode once, sample 10 frames, resize to 128x128 RGB
//     (one thread, and `--threads` clips in parallel as the cache builder does);
//   * a two-pass reader (grab() every frame to count, then decode again and
//     keep the picked frames) — what exact sampling costs when done naively;
//   * `ffmpeg -f null`: decoding every frame with nothing kept, once with all
//     clips in one process (the concat demuxer: pure decoding rate) and once
//     with one process per clip (start-up included, as a user would run it).
// Methods alternate over --rounds rounds; the fastest round of each is
// reported, as a table of clips/s and decoded source frames/s (wall clock),
// and CPU milliseconds per clip (all threads and child processes), which
// stays comparable when other work shares the machine. `--only TEXT` runs
// only the methods whose name contains TEXT (e.g. under a profiler).
#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <string>
#include <thread>
#include <vector>

#include "bench_clips.h"
#include "util/parallel_for.h"
#include "util/error.h"
#include "video/clip.h"
#include "video/video_writer.h"
#include "util/memory_tuning.h"

namespace fs = std::filesystem;
using namespace episodic;

namespace {

// CPU seconds used by this process and its finished children (ffmpeg runs).
double cpu_s() {
  rusage self{}, kids{};
  getrusage(RUSAGE_SELF, &self);
  getrusage(RUSAGE_CHILDREN, &kids);
  auto sec = [](const timeval& t) { return t.tv_sec + t.tv_usec * 1e-6; };
  return sec(self.ru_utime) + sec(self.ru_stime) + sec(kids.ru_utime) + sec(kids.ru_stime);
}

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

int run(const std::string& cmd) { return std::system(cmd.c_str()); }

// The naive exact reader: one pass to count, a second to pick.
Clip two_pass(const fs::path& p, const SampleOptions& o) {
  cv::VideoCapture cap(p.string(), cv::CAP_FFMPEG);
  int n = 0;
  while (cap.grab()) ++n;
  auto idx = sample_frame_indices(n, o.frames);
  cap.open(p.string(), cv::CAP_FFMPEG);
  Clip c;
  c.frames = o.frames, c.height = o.height, c.width = o.width;
  c.rgb.resize(c.frame_bytes() * o.frames);
  cv::Mat f, small;
  for (int k = 0, t = 0; t < o.frames && cap.grab(); ++k) {
    if (k != idx[t]) continue;
    cap.retrieve(f);
    cv::resize(f, small, cv::Size(o.width, o.height), 0, 0, cv::INTER_AREA);
    cv::Mat dst(o.height, o.width, CV_8UC3, c.frame(t));
    cv::cvtColor(small, dst, cv::COLOR_BGR2RGB);
    ++t;
  }
  return c;
}

}  // namespace

int main(int argc, char** argv) {
  episodic::keep_freed_memory_for_reuse();  // as the episodic tool runs (util/memory_tuning.h)
  int clips = 48, threads = 0, rounds = 3;
  fs::path dir = fs::temp_directory_path() / "episodic_decode_bench";
  std::string only;
  for (int i = 1; i + 1 < argc; i += 2) {
    std::string a = argv[i];
    if (a == "--clips") clips = std::atoi(argv[i + 1]);
    else if (a == "--threads") threads = std::atoi(argv[i + 1]);
    else if (a == "--dir") dir = argv[i + 1];
    else if (a == "--rounds") rounds = std::max(1, std::atoi(argv[i + 1]));
    else if (a == "--only") only = argv[i + 1];
    else {
      std::fprintf(stderr,
                   "usage: decode_bench [--clips N] [--threads T] [--rounds R] [--dir D] [--only TEXT]\n");
      return 2;
    }
  }
  threads = resolve_threads(threads);
  fs::create_directories(dir);
  const std::string ff = ffmpeg_binary();

  // 240p WebM like 20BN v2: 426x240, 12 fps, VP9, lengths 2..5 s.
  std::vector<fs::path> files;
  long long total_frames = 0;
  try {
    for (const auto& c : bench::make_bench_clips(dir, clips)) {
      files.push_back(c.path);
      total_frames += c.frames;
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "decode_bench: error: %s\n", e.what());
    return 1;
  }

  SampleOptions o;  // 10 frames -> 128x128
  const fs::path list = dir / "concat.txt";
  {
    std::FILE* fl = std::fopen(list.c_str(), "w");
    for (const auto& f : files) std::fprintf(fl, "file '%s'\n", f.c_str());
    std::fclose(fl);
  }
  auto ffmpeg_one = [&](const fs::path& f, const std::string& extra) {
    if (run(ff + " -nostdin -loglevel error " + extra + "-i '" + f.string() + "' -f null -") != 0)
      throw Error("ffmpeg failed on " + f.string());
  };
  // Each method processes every file once per round; rounds alternate the
  // methods so that a change of machine load hits all of them alike, and the
  // fastest round of each method is reported.
  struct Method {
    std::string name;
    std::function<void()> run_all;
    double best = 1e30, best_cpu = 1e30;
  };
  std::vector<Method> methods = {
      {"episodic read_clip (1 thread)",
       [&] {
         for (const auto& f : files) read_clip(f, o);
       }},
      {"episodic read_clip (" + std::to_string(threads) + " clips at once)",
       [&] { parallel_for(files.size(), threads, [&](size_t i) { read_clip(files[i], o); }); }},
      {"two-pass: count, then decode again",
       [&] {
         for (const auto& f : files) two_pass(f, o);
       }},
      // One ffmpeg process decoding every clip in turn (concat demuxer): its
      // pure decoding rate, without process start-up per clip.
      {"ffmpeg -f null, all clips in one process",
       [&] {
         if (run(ff + " -nostdin -loglevel error -f concat -safe 0 -i '" + list.string() + "' -f null -") !=
             0)
           throw Error("ffmpeg failed on the concat list " + list.string());
       }},
      {"ffmpeg -f null, one process per clip",
       [&] {
         for (const auto& f : files) ffmpeg_one(f, "");
       }},
      {"ffmpeg -threads 1 -f null, one process per clip",
       [&] {
         for (const auto& f : files) ffmpeg_one(f, "-threads 1 ");
       }},
  };
  if (!only.empty()) {
    std::vector<Method> kept;
    for (auto& m : methods)
      if (m.name.find(only) != std::string::npos) kept.push_back(std::move(m));
    if (kept.empty()) {
      std::fprintf(stderr, "decode_bench: error: no method's name contains '%s'\n", only.c_str());
      return 2;
    }
    methods = std::move(kept);
  }
  try {
    read_clip(files[0], o);  // warm the page cache and the libraries
    for (int round = 0; round < rounds; ++round)
      for (auto& m : methods) {
        const double t0 = now_s(), c0 = cpu_s();
        m.run_all();
        m.best = std::min(m.best, now_s() - t0);
        m.best_cpu = std::min(m.best_cpu, cpu_s() - c0);
      }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "decode_bench: error: %s\n", e.what());
    return 1;
  }
  struct Row {
    std::string name;
    double seconds, cpu;
  };
  std::vector<Row> rows;
  for (const auto& m : methods) rows.push_back({m.name, m.best, m.best_cpu});

  std::printf("decode + sample: %d WebM clips, 426x240 VP9, %lld frames in all; 10 frames -> 128x128 RGB\n",
              clips, total_frames);
  std::printf("%-48s %10s %14s %16s %14s\n", "method", "clips/s", "src frames/s", "vs ffmpeg 1 proc",
              "CPU ms/clip");
  double ref = 0;  // the one-process ffmpeg run, when it was measured
  for (const auto& r : rows)
    if (r.name.find("all clips in one process") != std::string::npos) ref = r.seconds;
  for (const auto& r : rows) {
    char vs[32] = "-";
    if (ref > 0) std::snprintf(vs, sizeof vs, "%.2fx", ref / r.seconds);
    std::printf("%-48s %10.1f %14.0f %16s %14.1f\n", r.name.c_str(), clips / r.seconds,
                total_frames / r.seconds, vs, 1000 * r.cpu / clips);
  }
  std::printf(
      "(best of %d rounds; %u hardware threads; ffmpeg and OpenCV pick their own decoder threads "
      "unless stated)\n",
      rounds, std::thread::hardware_concurrency());
  return 0;
}

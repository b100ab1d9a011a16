// memory_store_bench — the memory's two stores side by side: a SQLite file
// against a PostgreSQL server on the same machine, in one table.
//
//   memory_store_bench [--episodes 2000] [--dim 2000] [--batch 16] [--writers 4]
//                      [--queries 50] [--follows 20]
//
// Episodes are what memorize stores: a latent of `dim` float32 and 3 key
// frames of about 3 KB. Rows:
//   memorise, 1 writer     episodes/s, batches of --batch, one transaction each
//   memorise, N writers    episodes/s of N processes at once, disjoint sources
//   recall, first          ms: open the memory, read all latents, build the
//                          exact index, answer one query (top 5, key frames)
//   recall, warm           ms per query after that (median)
//   follower sees episode  ms from a writer's insert_batch() returning to a
//                          follower blocked in wait_for_change() waking (median, max)
// PostgreSQL is a throw-away server (memory/testing/pg_server.h) with
// fsync = on, on a Unix socket, so both stores make every commit durable
// (SQLite: synchronous = FULL). Both run on this machine's disk and cores.
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <functional>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "memory/memory.h"
#include "memory/memory_store.h"
#include "memory/testing/pg_server.h"
#include "testing/temp_dir.h"
#include "util/memory_tuning.h"

using namespace episodic;

namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

MemoryHeader bench_header(int64_t dim) {
  MemoryHeader h;
  h.latent_dim = dim;
  h.model_fingerprint = "bench00000000000";
  h.model_name = "bench";
  return h;
}

NewEpisode make_episode(int64_t i, int64_t dim) {
  NewEpisode e;
  e.source = "/bench/clip" + std::to_string(i) + ".webm";
  e.clip_id = "clip" + std::to_string(i);
  e.label = "class" + std::to_string(i % 50);
  e.latent.resize(static_cast<size_t>(dim));
  uint64_t s = static_cast<uint64_t>(i) * 0x9E3779B97F4A7C15ull + 1;
  for (auto& v : e.latent) {
    s ^= s << 13;
    s ^= s >> 7;
    s ^= s << 17;
    v = static_cast<float>(s >> 40) / static_cast<float>(1ull << 24) - 0.5f;
  }
  for (int k = 0; k < 3; ++k)
    e.key_frames.push_back({k * 4, "jpg", std::string(3000, static_cast<char>('a' + k))});
  return e;
}

// Stores episodes [first, first + n) in batches; returns the seconds taken.
double memorise(const std::string& loc, int64_t first, int64_t n, int64_t dim, int batch) {
  MemoryStore s = MemoryStore::open(loc);
  const double t0 = now_s();
  for (int64_t b = first; b < first + n; b += batch) {
    std::vector<NewEpisode> eps;
    for (int64_t i = b; i < std::min(first + n, b + batch); ++i) eps.push_back(make_episode(i, dim));
    s.insert_batch(eps);
  }
  return now_s() - t0;
}

// The 1-minute load average (/proc/loadavg), or -1: printed beside the table,
// since the machine may be shared with other work.
double load_average() {
  double l = -1;
  if (FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf", &l) != 1) l = -1;
    std::fclose(f);
  }
  return l;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

struct Row {
  double one_writer = 0, n_writers = 0, recall_first_ms = 0, recall_warm_ms = 0, follow_median_ms = 0,
         follow_max_ms = 0;
};

Row run(const std::string& name, const std::function<std::string()>& fresh, int64_t episodes, int64_t dim,
        int batch, int writers, int queries, int follows) {
  Row r;
  std::fprintf(stderr, "%s: memorise, 1 writer ...\n", name.c_str());
  {
    const std::string loc = fresh();
    MemoryStore::create_or_open(loc, bench_header(dim));
    r.one_writer = static_cast<double>(episodes) / memorise(loc, 0, episodes, dim, batch);

    std::fprintf(stderr, "%s: recall ...\n", name.c_str());
    const NewEpisode q = make_episode(episodes / 2, dim);
    RecallOptions opt;
    opt.top = 5;
    double t0 = now_s();
    Memory m = Memory::open(loc);
    m.recall(q.latent, opt);
    r.recall_first_ms = (now_s() - t0) * 1e3;
    std::vector<double> warm;
    for (int i = 0; i < queries; ++i) {
      const NewEpisode qi = make_episode(i * 37 % episodes, dim);
      t0 = now_s();
      m.recall(qi.latent, opt);
      warm.push_back((now_s() - t0) * 1e3);
    }
    r.recall_warm_ms = median(warm);

    std::fprintf(stderr, "%s: follower ...\n", name.c_str());
    MemoryStore w = MemoryStore::open(loc);
    std::vector<double> lat;
    for (int k = 0; k < follows; ++k) {
      std::atomic<double> woke{0};
      std::atomic<bool> ready{false};
      std::thread f([&] {
        MemoryStore fs = MemoryStore::open(loc, MemoryStore::read_only());
        const int64_t seq = fs.change_seq();
        fs.wait_for_change(seq, 0);  // connection and LISTEN set up before the writer goes
        ready = true;
        if (fs.wait_for_change(seq, 10000)) woke = now_s();
      });
      while (!ready) std::this_thread::sleep_for(std::chrono::milliseconds(1));
      std::this_thread::sleep_for(std::chrono::milliseconds(30));
      w.insert_batch({make_episode(episodes + 1000000 + k, dim)});
      const double committed = now_s();
      f.join();
      lat.push_back(woke > 0 ? (woke - committed) * 1e3 : 1e9);
    }
    r.follow_median_ms = median(lat);
    r.follow_max_ms = *std::max_element(lat.begin(), lat.end());
  }
  std::fprintf(stderr, "%s: memorise, %d writers ...\n", name.c_str(), writers);
  {
    const std::string loc = fresh();
    MemoryStore::create_or_open(loc, bench_header(dim));
    const int64_t per = episodes / writers;
    const double t0 = now_s();
    std::vector<pid_t> kids;
    for (int w = 0; w < writers; ++w) {
      const pid_t pid = fork();
      if (pid == 0) {
        try {
          memorise(loc, w * per, per, dim, batch);
        } catch (const std::exception& e) {
          std::fprintf(stderr, "writer %d: %s\n", w, e.what());
          _exit(3);
        }
        _exit(0);
      }
      kids.push_back(pid);
    }
    bool ok = true;
    for (pid_t k : kids) {
      int st = 0;
      waitpid(k, &st, 0);
      ok = ok && WIFEXITED(st) && WEXITSTATUS(st) == 0;
    }
    const double dt = now_s() - t0;
    const int64_t stored = MemoryStore::open(loc, MemoryStore::read_only()).size();
    if (!ok || stored != per * writers)
      std::fprintf(stderr, "%s: %d writers stored %lld of %lld\n", name.c_str(), writers,
                   static_cast<long long>(stored), static_cast<long long>(per * writers));
    r.n_writers = static_cast<double>(per * writers) / dt;
  }
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  episodic::keep_freed_memory_for_reuse();  // as the episodic tool runs (util/memory_tuning.h)
  CLI::App app{"memory_store_bench: SQLite file vs PostgreSQL server"};
  int64_t episodes = 2000, dim = 2000;
  int batch = 16, writers = 4, queries = 50, follows = 20;
  app.add_option("--episodes", episodes, "Episodes memorised per run");
  app.add_option("--dim", dim, "Latent size (2000 = paper-128)");
  app.add_option("--batch", batch, "Episodes per transaction");
  app.add_option("--writers", writers, "Processes memorising at once");
  app.add_option("--queries", queries, "Warm recall queries");
  app.add_option("--follows", follows, "Follower wake-ups measured");
  CLI11_PARSE(app, argc, argv);

  const double load_start = load_average();
  testing::TempDir dir;
  int n = 0;
  const Row lite = run(
      "sqlite", [&] { return (dir / ("m" + std::to_string(++n) + ".db")).string(); }, episodes, dim, batch,
      writers, queries, follows);
  testing::PgServer server({/*fsync=*/true, /*passwords=*/false});
  const Row pg = run(
      "postgresql", [&] { return server.create_database("m" + std::to_string(++n)); }, episodes, dim, batch,
      writers, queries, follows);

  std::printf("\nmemory store: %lld episodes of %lld float32 + 3 key frames of 3 KB, batches of %d\n",
              static_cast<long long>(episodes), static_cast<long long>(dim), batch);
  std::printf("%-34s %14s %14s\n", "", "SQLite file", "PostgreSQL");
  std::printf("%-34s %14.0f %14.0f\n", "memorise, 1 writer (episodes/s)", lite.one_writer, pg.one_writer);
  char label[64];
  std::snprintf(label, sizeof(label), "memorise, %d writers (episodes/s)", writers);
  std::printf("%-34s %14.0f %14.0f\n", label, lite.n_writers, pg.n_writers);
  std::printf("%-34s %14.1f %14.1f\n", "recall, first (ms)", lite.recall_first_ms, pg.recall_first_ms);
  std::printf("%-34s %14.2f %14.2f\n", "recall, warm (ms, median)", lite.recall_warm_ms, pg.recall_warm_ms);
  std::printf("%-34s %14.1f %14.1f\n", "follower sees episode (ms, median)", lite.follow_median_ms,
              pg.follow_median_ms);
  std::printf("%-34s %14.1f %14.1f\n", "follower sees episode (ms, max)", lite.follow_max_ms,
              pg.follow_max_ms);
  std::printf(
      "machine: %u cores, load average %.2f at the start, %.2f at the end (other work on "
      "the machine shares the cores and the disk: compare the two columns of one run)\n",
      std::thread::hardware_concurrency(), load_start, load_average());
  return 0;
}

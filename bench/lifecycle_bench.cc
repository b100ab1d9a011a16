// lifecycle_bench — a long-lived memory's upkeep on both stores, in one
// table: forgetting a share of it, the space given back, and a backup taken
// while a writer commits.
//
//   lifecycle_bench [--episodes 100000] [--dim 384] [--forget 10] [--stores sqlite,postgresql]
//
// Each store is filled with --episodes episodes (a latent of --dim float32,
// one key frame of about 3 KB, labels c0..c99, created one a second), then
// `memory forget --label` removes --forget % of them (the labels c0..), the
// way the CLI does (memory/forget.h: plan, one transaction, index files
// brought up to date). Rows: the fill, the forget (plan + removal in one
// transaction), the database size before the forget, after it, and after
// the vacuum (SQLite VACUUM; PostgreSQL leaves the space to autovacuum, so
// its size is measured without one). Then `memory backup` of what is left
// into a file while a second process commits batches of 100 episodes into
// the memory: the backup's time, its episodes and whether its latent checksum
// equals the one read in the backup's snapshot (backup_memory checks it; the
// bench checks the file again). PostgreSQL is a throw-away server
// (memory/testing/pg_server.h) with fsync = on.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>

#include <chrono>
#include <ctime>
#include <cstdio>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "memory/backup.h"
#include "memory/forget.h"
#include "memory/memory_copy.h"
#include "memory/memory_store.h"
#include "memory/testing/pg_server.h"
#include "testing/temp_dir.h"

using namespace episodic;

namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::string iso(int64_t second) {
  const std::time_t t = 1798761600 + second;  // 2027-01-01T00:00:00Z
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return b;
}

void fill(MemoryStore& s, int64_t n, int64_t dim) {
  uint64_t x = 88172645463325252ull;
  const std::string frame(3000, 'k');
  for (int64_t at = 0; at < n; at += 1000) {
    std::vector<NewEpisode> batch;
    for (int64_t i = at; i < std::min(n, at + 1000); ++i) {
      NewEpisode e;
      e.source = "/recordings/" + std::to_string(i / 10) + ".webm";
      e.start_s = static_cast<double>(i % 10);
      e.end_s = static_cast<double>(i % 10) + 1;
      e.label = "c" + std::to_string(i % 100);
      e.created_at = iso(i);
      e.latent.resize(static_cast<size_t>(dim));
      for (auto& v : e.latent) {
        x ^= x << 13, x ^= x >> 7, x ^= x << 17;
        v = static_cast<float>(x >> 40) / 16777216.0f - 0.5f;
      }
      e.key_frames.push_back({0, "jpg", frame});
      batch.push_back(std::move(e));
    }
    s.insert_batch(batch);
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app("lifecycle_bench");
  int64_t episodes = 100000, dim = 384, percent = 10;
  std::string stores = "sqlite,postgresql";
  app.add_option("--episodes", episodes);
  app.add_option("--dim", dim);
  app.add_option("--forget", percent, "percent of the episodes forgotten")->check(CLI::Range(1, 100));
  app.add_option("--stores", stores);
  CLI11_PARSE(app, argc, argv);

  MemoryHeader h;
  h.latent_dim = dim;
  h.model_fingerprint = "00000000000000aa";
  h.model_name = "bench";
  testing::TempDir dir;
  std::unique_ptr<testing::PgServer> server;
  std::printf("lifecycle_bench: %lld episodes of %lld-d latents + a 3 KB key frame, forget %lld %%\n\n",
              (long long)episodes, (long long)dim, (long long)percent);
  std::printf(
      "| store | fill s | forget s (%lld episodes) | size before | after forget | after vacuum | backup "
      "under a "
      "writer |\n",
      (long long)(episodes * percent / 100));
  std::printf("|---|---|---|---|---|---|---|\n");
  for (const std::string store : {"sqlite", "postgresql"}) {
    if (stores.find(store) == std::string::npos) continue;
    std::string loc;
    if (store == "sqlite") {
      loc = (dir / "m.db").string();
    } else {
      server = std::make_unique<testing::PgServer>(testing::PgServer::Options{true, false});
      loc = server->create_database("bench");
    }
    MemoryStore s = MemoryStore::create_or_open(loc, h);
    double t0 = now_s();
    fill(s, episodes, dim);
    const double fill_s = now_s() - t0;
    const int64_t before = s.disk_bytes();
    ForgetOptions o;
    for (int64_t l = 0; l < percent; ++l) o.scope.labels.push_back("c" + std::to_string(l));
    t0 = now_s();
    ForgetStats st = forget(s, o);
    const double forget_s = now_s() - t0;
    const int64_t after = s.disk_bytes();
    const bool compacted = s.vacuum();
    const int64_t vacuumed = s.disk_bytes();
    // A backup while another process writes.
    const pid_t writer = fork();
    if (writer == 0) {
      MemoryStore w = MemoryStore::open(loc);
      for (int64_t b = 0;; ++b) {
        std::vector<NewEpisode> batch;
        for (int64_t i = 0; i < 100; ++i) {
          NewEpisode e;
          e.source = "/live/" + std::to_string(b * 100 + i) + ".webm";
          e.latent.assign(static_cast<size_t>(dim), static_cast<float>(i));
          batch.push_back(std::move(e));
        }
        w.insert_batch(batch);
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    BackupOptions bo;
    bo.force = true;
    bo.progress = false;
    const int64_t at_start = s.size();
    t0 = now_s();
    const BackupStats bs = backup_memory(loc, dir / ("backup-" + store + ".db"), bo);
    const double backup_s = now_s() - t0;
    kill(writer, SIGKILL);
    waitpid(writer, nullptr, 0);
    const int64_t at_end = s.size();
    const bool equal = latent_checksum(
                           MemoryStore::open(dir / ("backup-" + store + ".db"), MemoryStore::read_only())
                               .latents()) == bs.checksum;
    char backup[160];
    std::snprintf(backup, sizeof backup, "%.2f s, %lld episodes (writer: %lld -> %lld), checksums %s",
                  backup_s, (long long)bs.episodes, (long long)at_start, (long long)at_end,
                  equal ? "equal" : "DIFFER");
    char vac[64];
    if (compacted) std::snprintf(vac, sizeof vac, "%.1f MB", vacuumed / 1e6);
    else std::snprintf(vac, sizeof vac, "%.1f MB (autovacuum: reused in place)", vacuumed / 1e6);
    std::printf("| %s | %.1f | %.2f (%lld removed) | %.1f MB | %.1f MB | %s | %s |\n", store.c_str(), fill_s,
                forget_s, (long long)st.removed, before / 1e6, after / 1e6, vac, backup);
    std::fflush(stdout);
  }
  return 0;
}

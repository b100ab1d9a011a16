#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <thread>

#include "data/cache_lock.h"
#include "data/clip_cache.h"
#include "data/clip_list.h"
#include "testing/clips.h"
#include "testing/errors.h"
#include "util/error.h"
#include "util/file_util.h"

namespace fs = std::filesystem;
using namespace episodic;
using episodic::testing::flat_clip;
using episodic::testing::temp_dir;
using episodic::testing::write_frame_folder;

namespace {

using episodic::testing::error_of;

// A folder-per-class dataset: 3 classes, videos and a frame folder, one
// broken clip.
ClipList small_dataset(const fs::path& root) {
  int seed = 0;
  for (const char* cls : {"a", "b", "c"})
    for (int k = 0; k < 3; ++k)
      write_video(root / cls / ("clip" + std::to_string(k) + ".webm"), flat_clip(14, 24, 32, seed += 7), {});
  write_frame_folder(root / "b" / "frames", flat_clip(11, 24, 32, 3));
  write_video(root / "c" / "short.webm", flat_clip(4, 24, 32), {});
  return load_dataset(root, {});
}

// The dataset is written once for all cache tests (video encoding dominates).
const ClipList& shared_dataset() {
  static const ClipList list = small_dataset(temp_dir("cache_data"));
  return list;
}

CacheOptions small_options() {
  CacheOptions o;
  o.frames = 6;
  o.height = 12;
  o.width = 16;
  o.threads = 2;
  return o;
}

}  // namespace

TEST(ClipCache, RoundTripsFramesExactlyAndKeepsTheIndex) {
  fs::path dir = temp_dir("cache_rt");
  const ClipList& list = shared_dataset();
  ASSERT_EQ(list.clips.size(), 11u);
  CacheOptions o = small_options();
  const int64_t stored = build_cache(list, dir / "cache", o);
  EXPECT_EQ(stored, 10);  // short.webm has 4 < 6 frames

  ClipCache cache = ClipCache::open(dir / "cache");
  ASSERT_EQ(cache.size(), 10u);
  EXPECT_EQ(cache.classes(), list.classes);
  EXPECT_EQ(cache.options().frames, 6);
  EXPECT_EQ(cache.options().height, 12);
  EXPECT_EQ(cache.options().width, 16);
  ASSERT_EQ(cache.unusable().size(), 1u);
  EXPECT_EQ(cache.unusable()[0].id, "c/short.webm");
  EXPECT_EQ(cache.unusable()[0].reason, "fewer frames than needed: has 4, needs 6");
  cache.verify();

  SampleOptions so;
  so.frames = o.frames, so.height = o.height, so.width = o.width;
  size_t j = 0;
  for (const auto& info : list.clips) {
    if (info.id == "c/short.webm") continue;
    ASSERT_LT(j, cache.size());
    EXPECT_EQ(cache.info(j).id, info.id);  // list order
    EXPECT_EQ(cache.info(j).label_index, info.label_index);
    EXPECT_EQ(cache.info(j).source, info.source);
    Clip direct = read_clip(info.source, so);
    Clip cached = cache.read(j);
    EXPECT_EQ(cached.frames, 6);
    EXPECT_EQ(cached.rgb, direct.rgb) << info.id;  // byte for byte
    std::vector<uint8_t> buf(cached.rgb.size());
    cache.read_into(j, buf.data());
    EXPECT_EQ(buf, direct.rgb);
    ++j;
  }
  EXPECT_EQ(cache.find("b/frames").value(), *cache.find("b/frames"));
  EXPECT_FALSE(cache.find("nope").has_value());

  // Reads from several threads at once see the same bytes.
  std::vector<std::thread> th;
  std::atomic<int> mismatches{0};
  const std::vector<uint8_t> first = cache.read(0).rgb;
  for (int t = 0; t < 4; ++t)
    th.emplace_back([&] {
      for (int k = 0; k < 50; ++k)
        if (cache.read(0).rgb != first) ++mismatches;
    });
  for (auto& x : th) x.join();
  EXPECT_EQ(mismatches.load(), 0);
}

TEST(ClipCache, RerunIsANoOpAndOtherSettingsAreRefused) {
  fs::path dir = temp_dir("cache_rerun");
  const ClipList& list = shared_dataset();
  CacheOptions o = small_options();
  build_cache(list, dir / "cache", o);
  auto t0 = fs::last_write_time(dir / "cache" / "shard-00000.bin");
  auto idx0 = read_file(dir / "cache" / "index.json");
  EXPECT_EQ(build_cache(list, dir / "cache", o), 10);
  EXPECT_EQ(fs::last_write_time(dir / "cache" / "shard-00000.bin"), t0);
  EXPECT_EQ(read_file(dir / "cache" / "index.json"), idx0);

  CacheOptions other = o;
  other.frames = 8;
  std::string e = error_of([&] { build_cache(list, dir / "cache", other); });
  EXPECT_NE(e.find("was made with frames=6 size=16x12"), std::string::npos) << e;
  EXPECT_NE(e.find("asked for frames=8 size=16x12"), std::string::npos) << e;

  ClipList fewer = list;
  fewer.clips.pop_back();
  e = error_of([&] { build_cache(fewer, dir / "cache", o); });
  EXPECT_NE(e.find("different clip list"), std::string::npos) << e;

  // No temporary folders are left next to the cache.
  int entries = 0;
  for (const auto& x : fs::directory_iterator(dir)) (void)x, ++entries;
  EXPECT_EQ(entries, 1);  // the cache alone

  fs::create_directories(dir / "occupied");
  write_file_atomic(dir / "occupied" / "thesis.tex", "precious");
  e = error_of([&] { build_cache(list, dir / "occupied", o); });
  EXPECT_NE(e.find("is not a clip cache"), std::string::npos) << e;
  EXPECT_EQ(read_file(dir / "occupied" / "thesis.tex"), "precious");
}

TEST(ClipCache, TruncatedOrCorruptShardsGiveClearErrors) {
  fs::path dir = temp_dir("cache_corrupt");
  const ClipList& list = shared_dataset();
  build_cache(list, dir / "cache", small_options());
  const fs::path shard = dir / "cache" / "shard-00000.bin";
  const std::string good = read_file(shard);

  fs::resize_file(shard, good.size() - 100);
  std::string e = error_of([&] { ClipCache::open(dir / "cache"); });
  EXPECT_NE(e.find("shard-00000.bin' is truncated"), std::string::npos) << e;

  std::string bad_magic = good;
  bad_magic[0] = 'X';
  write_file_atomic(shard, bad_magic);
  e = error_of([&] { ClipCache::open(dir / "cache"); });
  EXPECT_NE(e.find("bad magic"), std::string::npos) << e;

  std::string bad_frames = good;
  bad_frames[16] = 9;  // header: frames
  write_file_atomic(shard, bad_frames);
  e = error_of([&] { ClipCache::open(dir / "cache"); });
  EXPECT_NE(e.find("header says 9 frames"), std::string::npos) << e;

  std::string flipped = good;
  flipped[64 + 1000] ^= 0x55;  // inside the first clip
  write_file_atomic(shard, flipped);
  ClipCache c = ClipCache::open(dir / "cache");
  e = error_of([&] { c.verify(); });
  EXPECT_NE(e.find("fails its checksum"), std::string::npos) << e;
  EXPECT_NE(e.find(c.info(0).id), std::string::npos) << e;

  write_file_atomic(shard, good);
  write_file_atomic(dir / "cache" / "index.json", "{\"format\": \"episodic-clip-cache\",");
  e = error_of([&] { ClipCache::open(dir / "cache"); });
  EXPECT_NE(e.find("index.json' is corrupt"), std::string::npos) << e;

  e = error_of([&] { ClipCache::open(dir / "nothing"); });
  EXPECT_NE(e.find("is not a clip cache"), std::string::npos) << e;
}

namespace {

// Runs fn() in a child process after `go` is readable; the child's exit
// status is 0 when fn() returned, 1 when it threw (message on stderr). The
// child ends with _exit, so no test-process cleanup runs in it.
pid_t fork_after(int go, const std::function<void()>& fn) {
  const pid_t pid = ::fork();
  if (pid != 0) return pid;
  char c;
  if (::read(go, &c, 1) != 1) ::_exit(3);
  try {
    fn();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "child %d: %s\n", static_cast<int>(::getpid()), e.what());
    ::_exit(1);
  }
  ::_exit(0);
}

int exit_status(pid_t pid) {
  int st = 0;
  if (::waitpid(pid, &st, 0) != pid) return -1;
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

}  // namespace

// Two processes build the same cache at the same moment (as two ranks of a
// run, or two `dataset cache` commands do): one builds, the other waits and
// takes the finished cache; both succeed and the cache is whole.
TEST(ClipCache, TwoProcessesBuildingOneCacheAtOnceBothGetIt) {
  fs::path dir = temp_dir("cache_race");
  const ClipList& list = shared_dataset();
  const CacheOptions o = small_options();
  for (int round = 0; round < 3; ++round) {
    const fs::path out = dir / ("cache" + std::to_string(round));
    int go[2];
    ASSERT_EQ(::pipe(go), 0);
    const pid_t a = fork_after(go[0], [&] {
      if (build_cache(list, out, o) != 10) throw Error("wrong count");
    });
    const pid_t b = fork_after(go[0], [&] {
      if (build_cache(list, out, o) != 10) throw Error("wrong count");
    });
    ASSERT_EQ(::write(go[1], "ab", 2), 2);  // both start together
    ::close(go[0]);
    ::close(go[1]);
    EXPECT_EQ(exit_status(a), 0) << "round " << round;
    EXPECT_EQ(exit_status(b), 0) << "round " << round;
    ClipCache c = ClipCache::open(out);
    EXPECT_EQ(c.size(), 10u);
    EXPECT_NO_THROW(c.verify());
  }
  // Nothing but the three caches is left: no temporary folder, no lock file.
  int entries = 0;
  for (const auto& x : fs::directory_iterator(dir)) (void)x, ++entries;
  EXPECT_EQ(entries, 3);
}

// The lock names its holder to whoever waits, and a holder killed with
// SIGKILL leaves no stale lock.
TEST(CacheBuildLock, WaitersLearnTheHolderAndAKilledHolderFreesTheLock) {
  fs::path dir = temp_dir("cache_lock");
  const fs::path cache = dir / "c";
  EXPECT_FALSE(CacheBuildLock::wait_for_builder(cache));  // no lock file yet
  int go[2], held[2];
  ASSERT_EQ(::pipe(go), 0);
  ASSERT_EQ(::pipe(held), 0);
  const pid_t holder = fork_after(go[0], [&] {
    CacheBuildLock lock = CacheBuildLock::acquire(cache);
    if (::write(held[1], "h", 1) != 1) throw Error("pipe");
    ::pause();  // until killed
  });
  ASSERT_EQ(::write(go[1], "g", 1), 1);
  char c;
  ASSERT_EQ(::read(held[0], &c, 1), 1);
  EXPECT_TRUE(fs::exists(CacheBuildLock::lock_path(cache)));
  EXPECT_EQ(CacheBuildLock::lock_path(dir / "c/"), dir / "c.lock");

  std::string seen;
  const bool waited = CacheBuildLock::wait_for_builder(cache, [&](const std::string& who) {
    seen = who;
    ::kill(holder, SIGKILL);  // the build dies: the wait must end anyway
  });
  EXPECT_TRUE(waited);
  EXPECT_EQ(seen.rfind("pid " + std::to_string(holder) + " on ", 0), 0u) << seen;
  EXPECT_EQ(exit_status(holder), 128 + SIGKILL);
  {
    bool notified = false;
    CacheBuildLock mine = CacheBuildLock::acquire(cache, [&](const std::string&) { notified = true; });
    EXPECT_FALSE(notified);  // free at once
    mine.remove_file();
  }
  EXPECT_FALSE(fs::exists(CacheBuildLock::lock_path(cache)));
  for (int fd : {go[0], go[1], held[0], held[1]}) ::close(fd);
}

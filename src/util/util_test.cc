#include <gtest/gtest.h>

#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <thread>
#include <vector>
#include <filesystem>

#include "testing/temp_dir.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/memory_tuning.h"
#include "util/npy.h"
#include "util/parallel_for.h"
#include "util/progress.h"
#include "util/psnr.h"
#include "util/random.h"
#include "util/stop_signal.h"

#include <atomic>
#include <cmath>
#include <numeric>
#include <random>

namespace fs = std::filesystem;
using namespace episodic;

TEST(FileUtil, AtomicWriteReplacesWholeAndLeavesNoTemp) {
  const fs::path dir = episodic::testing::temp_root() / "util_atomic";  // write_file_atomic makes it
  fs::remove_all(dir);
  write_file_atomic(dir / "a" / "x.txt", "first");
  write_file_atomic(dir / "a" / "x.txt", "second");
  EXPECT_EQ(read_file(dir / "a" / "x.txt"), "second");
  int n = 0;
  for (auto& e : fs::directory_iterator(dir / "a")) (void)e, ++n;
  EXPECT_EQ(n, 1);
}

TEST(FileUtil, FailedWriterKeepsOldFile) {
  const fs::path dir = episodic::testing::temp_root() / "util_keep";
  fs::remove_all(dir);
  write_file_atomic(dir / "y.bin", "keep me");
  EXPECT_THROW(write_atomic_with(dir / "y.bin", [](const fs::path&) { throw Error("boom"); }), Error);
  EXPECT_EQ(read_file(dir / "y.bin"), "keep me");
}

TEST(FileUtil, ReadMissingFileNamesIt) {
  try {
    read_file("/nonexistent/episodic.json");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/episodic.json"), std::string::npos);
  }
}

TEST(FileUtil, Fnv1aKnownValue) {
  // FNV-1a 64 of "a" is 0xaf63dc4c8601ec8c (published test vector).
  EXPECT_EQ(hex64(fnv1a64("a", 1)), "af63dc4c8601ec8c");
}

TEST(Check, ThrowsWithMessage) {
  try {
    int n = 3;
    EPISODIC_CHECK(n == 4, "n is " << n);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("n is 3"), std::string::npos);
  }
}

// A failed check names the source file and line, not the build folder.
TEST(Check, NamesTheFileWithoutItsFolders) {
  try {
    EPISODIC_CHECK(1 + 1 == 3, "arithmetic");
    FAIL();
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.rfind("util_test.cc:", 0), 0u) << m;
    EXPECT_EQ(m.find('/'), std::string::npos) << m;
  }
  EXPECT_STREQ(detail::source_file_name("/a/b/src/x.cc"), "x.cc");
  EXPECT_STREQ(detail::source_file_name("x.cc"), "x.cc");
}

TEST(Random, SplitMix64IsTheReferenceSequence) {
  // splitmix64 seeded with 0 (Vigna's reference implementation).
  SplitMix64 r(0);
  EXPECT_EQ(r.next(), 0xe220a8397b1dcdafull);
  EXPECT_EQ(r.next(), 0x6e789e6aa1b965f4ull);
  EXPECT_EQ(splitmix64(0), 0xe220a8397b1dcdafull);
  EXPECT_EQ(mix_seed(1, 2), splitmix64(splitmix64(1) ^ 2));
}

TEST(Random, ShufflesArePermutationsAndSeeded) {
  std::vector<int> v(50);
  std::iota(v.begin(), v.end(), 0);
  std::vector<int> a = v, b = v, c = v;
  std::mt19937_64 ra(7), rb(7), rc(8);
  shuffle(a, ra);
  shuffle(b, rb);
  shuffle(c, rc);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  EXPECT_NE(a, v);
  std::sort(a.begin(), a.end());
  EXPECT_EQ(a, v);
  std::vector<int> s = v;
  SplitMix64 rs(3);
  sample_prefix(s, 10, rs);
  std::sort(s.begin(), s.end());
  EXPECT_EQ(s, v);
  for (int i = 0; i < 1000; ++i) EXPECT_LT(uniform_below(7, rs), 7u);
}

TEST(ParallelFor, EveryIndexOnceAndTheFirstErrorRethrown) {
  std::vector<std::atomic<int>> hits(100);
  parallel_for(hits.size(), 4, [&](size_t i) { hits[i]++; });
  for (auto& h : hits) EXPECT_EQ(h.load(), 1);
  EXPECT_THROW(parallel_for(10, 2,
                            [](size_t i) {
                              if (i == 3) throw Error("three");
                            }),
               Error);
}

TEST(Psnr, OneDefinition) {
  EXPECT_NEAR(psnr_from_mse(0.01), 20.0, 1e-12);
  EXPECT_TRUE(std::isinf(psnr_from_mse(0.0)));
  // A relu output above 1 is clipped: it scores as the 1 it is shown as.
  const std::vector<float> out = {1.7f, 0.5f}, truth = {1.0f, 0.4f};
  EXPECT_NEAR(psnr(out.data(), truth.data(), 2), 10 * std::log10(1 / (0.01 / 2)), 1e-5);
}

TEST(Npy, WriteThenReadRoundTrips) {
  const fs::path p = episodic::testing::temp_dir("util_npy") / "a.npy";
  const std::vector<float> v = {1.5f, -2.0f, 3.25f, 0.0f, 7.0f, 8.5f};
  write_npy(p, v.data(), 2, 3);
  const NpyArray a = read_npy(p);
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.data, v);
  write_file_atomic(p, "not numpy");
  EXPECT_THROW(read_npy(p), Error);
  fs::remove(p);
}

TEST(Progress, CountsAndFormats) {
  Progress p("test", 10, "steps", 1e9);
  p.advance(3);
  p.set(7);
  EXPECT_EQ(p.done(), 7);
  p.finish();
  EXPECT_EQ(format_duration(65), "1:05");
  EXPECT_EQ(format_duration(3725), "1:02:05");
}

TEST(Progress, AnEstimatedTotalGrowsWithTheCount) {
  Progress p("frames", 27, "frames", 1e9);
  p.advance(27);
  EXPECT_EQ(p.total(), 27);
  p.advance(1);
  EXPECT_EQ(p.done(), 28);
  EXPECT_EQ(p.total(), 28);  // never "28/27"
  Progress unknown("frames", 0, "frames", 1e9);
  unknown.advance(5);
  EXPECT_EQ(unknown.total(), 0);  // unknown stays unknown
  p.finish();
  unknown.finish();
}

TEST(MemoryTuning, FreedFrameSizedBlocksAreReusedWithoutNewPageFaults) {
#if defined(__GLIBC__)
  if (std::getenv("GLIBC_TUNABLES") || std::getenv("MALLOC_TRIM_THRESHOLD_") ||
      std::getenv("MALLOC_MMAP_THRESHOLD_"))
    GTEST_SKIP() << "the environment sets malloc's tuning";
  ASSERT_TRUE(keep_freed_memory_for_reuse());
  EXPECT_TRUE(keep_freed_memory_for_reuse());  // once per process
  // What decoding a clip does: 40 frame buffers of 160 KB live at once,
  // written, then all freed; the next clip does the same.
  auto one_clip = [] {
    std::vector<char*> frames;
    for (int i = 0; i < 40; ++i) {
      auto* p = static_cast<char*>(std::malloc(160 << 10));
      std::memset(p, i, 160 << 10);
      frames.push_back(p);
    }
    for (char* p : frames) std::free(p);
  };
  auto faults = [] {
    rusage u{};
    getrusage(RUSAGE_SELF, &u);
    return u.ru_minflt;
  };
  one_clip();  // the first clip takes its pages from the kernel
  const long before = faults();
  for (int clip = 0; clip < 10; ++clip) one_clip();
  // 10 clips of 40 × 160 KB would be 16,000 page faults if every clip took
  // fresh pages (glibc's default trims the freed heap after each clip).
  EXPECT_LT(faults() - before, 400);
#else
  GTEST_SKIP() << "not glibc";
#endif
}

TEST(MemoryTuning, StreamedArraysGetWholeAlignedHugePageBlocks) {
  // Below 2 MiB: plain malloc. From 2 MiB: 2 MiB-aligned (so the kernel can
  // back it with huge pages); the contents behave as any vector's.
  std::vector<float, HugePageAllocator<float>> small(100, 1.5f);
  EXPECT_EQ(small[99], 1.5f);
  std::vector<float, HugePageAllocator<float>> big;
  for (int i = 0; i < (3 << 20) / 4; ++i) big.push_back(static_cast<float>(i));
  EXPECT_EQ(reinterpret_cast<uintptr_t>(big.data()) % (size_t{2} << 20), 0u);
  EXPECT_EQ(big[123456], 123456.0f);
  EXPECT_EQ(big.back(), static_cast<float>((3 << 20) / 4 - 1));
  free_for_streaming(nullptr);  // nothing
}

TEST(StopSignal, ASignalSetsTheFlagAndWakesTheWaiter) {
  StopSignal stop("");
  EXPECT_FALSE(stop.requested());
  std::atomic<bool> woke{false};
  std::thread waiter([&] {
    stop.wait();
    woke = true;
  });
  ASSERT_EQ(::raise(SIGTERM), 0);
  waiter.join();
  EXPECT_TRUE(woke);
  EXPECT_TRUE(stop.requested());
  EXPECT_TRUE(stop.flag().load());
  EXPECT_EQ(stop.signal_number(), SIGTERM);
  stop.wait();  // returns at once once requested
}

TEST(StopSignal, RequestFromCodeAndOneAtATime) {
  {
    StopSignal stop("");
    EXPECT_THROW(StopSignal second(""), Error);
    std::thread waiter([&] { stop.wait(); });
    stop.request();
    waiter.join();
    EXPECT_TRUE(stop.requested());
    EXPECT_EQ(stop.signal_number(), 0);
  }
  // The destructor restored the previous handler and a new one starts clear.
  struct sigaction now {};
  sigaction(SIGINT, nullptr, &now);
  EXPECT_EQ(now.sa_handler, SIG_DFL);
  StopSignal again("");
  EXPECT_FALSE(again.requested());
}

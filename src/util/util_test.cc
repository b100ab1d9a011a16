#include <gtest/gtest.h>

#include <filesystem>

#include "util/error.h"
#include "util/file_util.h"
#include "util/progress.h"

namespace fs = std::filesystem;
using namespace episodic;

TEST(FileUtil, AtomicWriteReplacesWholeAndLeavesNoTemp) {
  fs::path dir = fs::temp_directory_path() / "episodic_util_test";
  fs::remove_all(dir);
  write_file_atomic(dir / "a" / "x.txt", "first");
  write_file_atomic(dir / "a" / "x.txt", "second");
  EXPECT_EQ(read_file(dir / "a" / "x.txt"), "second");
  int n = 0;
  for (auto& e : fs::directory_iterator(dir / "a")) (void)e, ++n;
  EXPECT_EQ(n, 1);
}

TEST(FileUtil, FailedWriterKeepsOldFile) {
  fs::path dir = fs::temp_directory_path() / "episodic_util_test2";
  fs::remove_all(dir);
  write_file_atomic(dir / "y.bin", "keep me");
  EXPECT_THROW(write_atomic_with(dir / "y.bin", [](const fs::path&) { throw Error("boom"); }),
               Error);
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

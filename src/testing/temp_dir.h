// episodic/testing/temp_dir.h — temporary folders for tests.
//
// Usage (in a gtest):
//   episodic::testing::TempDir dir;                     // fresh, removed at scope end
//   write(dir / "a.npy");
//   fs::path d = episodic::testing::temp_dir("cache");  // <per-process root>/cache, emptied
//
// TempDir is unique per object (process id + random suffix) and removes its
// tree in the destructor. temp_dir(name) gives a named folder under one
// per-process root that is removed when the process exits, for suites that
// share folders between tests. Test-only (library episodic_testing).
#pragma once

#include <unistd.h>

#include <filesystem>
#include <random>
#include <string>

namespace episodic::testing {

/// A fresh temporary folder, removed (with everything in it) by the destructor.
struct TempDir {
  std::filesystem::path path;
  TempDir() {
    std::random_device rd;
    path = std::filesystem::temp_directory_path() /
           ("episodic-test-" + std::to_string(getpid()) + "-" + std::to_string(rd()));
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::filesystem::path operator/(const std::string& name) const { return path / name; }
};

/// The per-process folder that temp_dir() folders live in; removed at exit.
inline std::filesystem::path temp_root() {
  return std::filesystem::temp_directory_path() / ("episodic-test-" + std::to_string(::getpid()));
}
struct TempRootRemover {
  ~TempRootRemover() {
    std::error_code ec;
    std::filesystem::remove_all(temp_root(), ec);
  }
};
inline TempRootRemover temp_root_remover;

/// temp_root() / name, created empty (an existing one is cleared first).
inline std::filesystem::path temp_dir(const std::string& name) {
  auto d = temp_root() / name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

}  // namespace episodic::testing

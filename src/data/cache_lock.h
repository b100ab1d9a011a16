// episodic/data/cache_lock.h — one builder per clip cache folder, across
// processes (ranks of one run, two `dataset cache` commands, a train and an
// eval on one machine or over a shared file system).
//
// Usage:
//   episodic::CacheBuildLock lock = episodic::CacheBuildLock::acquire("cache/synth-10x64");
//   // ... nobody else builds cache/synth-10x64 until `lock` is destroyed ...
//   // a reader: returns at once unless a build of the folder is under way
//   episodic::CacheBuildLock::wait_for_builder("cache/synth-10x64");
//
// The lock is an advisory flock(2) on the file `<cache>.lock` beside the cache
// folder (the folder itself does not exist while it is built). The holder
// writes its pid and host name into the file, so a process that has to wait
// can say whom it waits for. The kernel releases the lock when the holder
// exits, however it exits (kill -9 included), so a lock is never stale. A
// builder that completed the cache deletes the file before it unlocks
// (remove_file()): whoever locks after that finds the cache complete and does
// not build, so the deletion cannot let two builds run at once. A build that
// failed leaves the file; it holds no data.
// Thread-safety: a CacheBuildLock is owned by one thread; flock locks belong
// to an open file, so two locks taken in one process exclude each other too.
#pragma once

#include <filesystem>
#include <functional>
#include <optional>
#include <string>

namespace episodic {

class CacheBuildLock {
 public:
  /// Who holds the lock: "pid N on HOST" as the holder wrote it.
  using WaitNotice = std::function<void(const std::string& holder)>;

  /// Takes the lock of cache folder `dir`, creating `dir`'s parent folder and
  /// the lock file when needed. When another process holds it, calls
  /// `on_wait(holder)` once (default: prints "waiting for clip cache 'DIR'
  /// being built by pid N on HOST" to stderr) and blocks until it is free.
  /// Throws Error naming the lock file when it cannot be created or locked.
  static CacheBuildLock acquire(const std::filesystem::path& dir, const WaitNotice& on_wait = {});
  /// When some process holds the lock of `dir` (a build is under way), calls
  /// `on_wait(holder)` (default: the line above) and blocks until the build
  /// ended; returns whether it waited. Needs only read access to the lock
  /// file; no lock file → false at once. Must not be called by the holder.
  static bool wait_for_builder(const std::filesystem::path& dir, const WaitNotice& on_wait = {});
  /// `<dir>.lock`.
  static std::filesystem::path lock_path(const std::filesystem::path& dir);

  /// Deletes the lock file (still holding the lock); call once the cache is
  /// complete. Errors are ignored: a file left behind is harmless.
  void remove_file();

  CacheBuildLock(CacheBuildLock&& other) noexcept;
  CacheBuildLock& operator=(CacheBuildLock&& other) noexcept;
  CacheBuildLock(const CacheBuildLock&) = delete;
  CacheBuildLock& operator=(const CacheBuildLock&) = delete;
  /// Releases the lock.
  ~CacheBuildLock();

 private:
  CacheBuildLock(int fd, std::filesystem::path path) : fd_(fd), path_(std::move(path)) {}
  int fd_ = -1;
  std::filesystem::path path_;
};

}  // namespace episodic

#include "data/cache_lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <string>

#include "util/error.h"

namespace episodic {
namespace fs = std::filesystem;

namespace {

std::string holder_of(int fd) {
  std::string s;
  // The holder writes its name just after it locked: give it a moment.
  for (int tries = 0; tries < 5 && s.empty(); ++tries) {
    if (tries > 0) ::usleep(40 * 1000);
    char buf[256] = {};
    const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
    s = n > 0 ? std::string(buf, static_cast<size_t>(n)) : std::string();
    while (!s.empty() && (s.back() == '\n' || s.back() == '\r')) s.pop_back();
  }
  return s.empty() ? std::string("another process") : s;
}

void print_notice(const fs::path& dir, const std::string& holder) {
  std::fprintf(stderr, "waiting for clip cache '%s' being built by %s\n", dir.string().c_str(),
               holder.c_str());
}

// flock that retries when a signal interrupts the wait.
int flock_retry(int fd, int op) {
  int r;
  do r = ::flock(fd, op);
  while (r != 0 && errno == EINTR);
  return r;
}

}  // namespace

fs::path CacheBuildLock::lock_path(const fs::path& dir) {
  fs::path p = dir.lexically_normal();
  if (p.filename().empty()) p = p.parent_path();  // "cache/x/" → "cache/x"
  p += ".lock";
  return p;
}

CacheBuildLock CacheBuildLock::acquire(const fs::path& dir, const WaitNotice& on_wait) {
  const fs::path path = lock_path(dir);
  std::error_code ec;
  if (path.has_parent_path()) fs::create_directories(path.parent_path(), ec);
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0)
    throw Error("cannot create the lock file '" + path.string() + "' of clip cache '" + dir.string() +
                "': " + std::strerror(errno));
  if (flock_retry(fd, LOCK_EX | LOCK_NB) != 0) {
    if (errno != EWOULDBLOCK) {
      const int e = errno;
      ::close(fd);
      throw Error("cannot lock '" + path.string() + "': " + std::strerror(e));
    }
    const std::string holder = holder_of(fd);
    if (on_wait) on_wait(holder);
    else print_notice(dir, holder);
    if (flock_retry(fd, LOCK_EX) != 0) {
      const int e = errno;
      ::close(fd);
      throw Error("cannot lock '" + path.string() + "': " + std::strerror(e));
    }
  }
  char host[128] = {};
  if (::gethostname(host, sizeof host - 1) != 0) std::strcpy(host, "?");
  const std::string who = "pid " + std::to_string(::getpid()) + " on " + host + "\n";
  // Best effort: the text only names the builder for those who wait.
  if (::ftruncate(fd, 0) == 0) (void)!::pwrite(fd, who.data(), who.size(), 0);
  return CacheBuildLock(fd, path);
}

bool CacheBuildLock::wait_for_builder(const fs::path& dir, const WaitNotice& on_wait) {
  const fs::path path = lock_path(dir);
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  bool waited = false;
  if (flock_retry(fd, LOCK_SH | LOCK_NB) != 0 && errno == EWOULDBLOCK) {
    const std::string holder = holder_of(fd);
    if (on_wait) on_wait(holder);
    else print_notice(dir, holder);
    waited = true;
    flock_retry(fd, LOCK_SH);
  }
  ::close(fd);  // releases the shared lock
  return waited;
}

void CacheBuildLock::remove_file() {
  std::error_code ec;
  if (fd_ >= 0) fs::remove(path_, ec);
}

CacheBuildLock::CacheBuildLock(CacheBuildLock&& other) noexcept
    : fd_(other.fd_), path_(std::move(other.path_)) {
  other.fd_ = -1;
}

CacheBuildLock& CacheBuildLock::operator=(CacheBuildLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = other.fd_;
    path_ = std::move(other.path_);
    other.fd_ = -1;
  }
  return *this;
}

CacheBuildLock::~CacheBuildLock() {
  if (fd_ >= 0) ::close(fd_);  // closing the last descriptor releases the flock
}

}  // namespace episodic

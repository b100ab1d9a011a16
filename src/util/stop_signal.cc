#include "util/stop_signal.h"

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <csignal>
#include <cstring>

#include "util/error.h"

namespace episodic {
namespace {

std::atomic<int> g_signal{0};
std::atomic<bool> g_requested{false};
std::atomic<bool> g_installed{false};
struct sigaction g_old_int, g_old_term;
// What the first signal writes, and a pipe that becomes readable at the first
// request: both usable from a signal handler (write(2) is async-signal-safe).
char g_message[256];
size_t g_message_len = 0;
int g_pipe[2] = {-1, -1};

void wake() {
  const char byte = 1;
  ssize_t ignored = ::write(g_pipe[1], &byte, 1);
  (void)ignored;
}

extern "C" void on_stop_signal(int sig) {
  if (g_requested.exchange(true)) _exit(130);  // second signal: stop now
  g_signal.store(sig);
  ssize_t ignored = ::write(2, g_message, g_message_len);
  (void)ignored;
  wake();
}

}  // namespace

StopSignal::StopSignal(const std::string& message) {
  EPISODIC_CHECK(!g_installed.exchange(true), "one StopSignal at a time");
  if (::pipe2(g_pipe, O_CLOEXEC | O_NONBLOCK) != 0) {
    g_installed = false;
    throw Error(std::string("cannot create the stop signal's pipe: ") + std::strerror(errno));
  }
  g_message_len = std::min(message.size(), sizeof g_message);
  std::memcpy(g_message, message.data(), g_message_len);
  g_signal = 0;
  g_requested = false;
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART;  // the loop polls the flag; blocking calls carry on
  sigaction(SIGINT, &sa, &g_old_int);
  sigaction(SIGTERM, &sa, &g_old_term);
}

StopSignal::~StopSignal() {
  sigaction(SIGINT, &g_old_int, nullptr);
  sigaction(SIGTERM, &g_old_term, nullptr);
  ::close(g_pipe[0]);
  ::close(g_pipe[1]);
  g_pipe[0] = g_pipe[1] = -1;
  g_installed = false;
}

bool StopSignal::requested() const { return g_requested.load(); }
const std::atomic<bool>& StopSignal::flag() const { return g_requested; }
int StopSignal::signal_number() const { return g_signal.load(); }

void StopSignal::request() {
  if (!g_requested.exchange(true)) wake();
}

void StopSignal::wait() const {
  // The pipe stays readable once written (nothing reads it), so every
  // waiter wakes, now and later.
  pollfd p{g_pipe[0], POLLIN, 0};
  while (!g_requested.load()) {
    if (::poll(&p, 1, -1) < 0 && errno != EINTR)
      throw Error(std::string("waiting for a stop signal: ") + std::strerror(errno));
  }
}

}  // namespace episodic

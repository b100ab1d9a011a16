#include "train/stop_signal.h"

#include <unistd.h>

#include <atomic>
#include <csignal>

#include "util/error.h"

namespace episodic {
namespace {

std::atomic<int> g_signal{0};
std::atomic<bool> g_requested{false};
std::atomic<bool> g_installed{false};
struct sigaction g_old_int, g_old_term;

extern "C" void on_stop_signal(int sig) {
  if (g_requested.exchange(true)) _exit(130);  // second signal: stop now
  g_signal.store(sig);
  const char msg[] = "\nstopping after this step (writing a checkpoint); signal again to quit now\n";
  ssize_t ignored = ::write(2, msg, sizeof msg - 1);
  (void)ignored;
}

}  // namespace

StopSignal::StopSignal() {
  EPISODIC_CHECK(!g_installed.exchange(true), "one StopSignal at a time");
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
  g_installed = false;
}

bool StopSignal::requested() const { return g_requested.load(); }
int StopSignal::signal_number() const { return g_signal.load(); }
void StopSignal::request() { g_requested = true; }

}  // namespace episodic

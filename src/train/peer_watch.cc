#include "train/peer_watch.h"

#include <torch/csrc/distributed/c10d/Store.hpp>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

namespace episodic {

namespace {

using Clock = std::chrono::steady_clock;
constexpr auto kBeat = std::chrono::milliseconds(1000);

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

std::string text(const std::vector<uint8_t>& v) { return std::string(v.begin(), v.end()); }
std::vector<uint8_t> bytes(const std::string& s) { return std::vector<uint8_t>(s.begin(), s.end()); }

std::string what_of(const std::exception& e) {
  if (auto* c = dynamic_cast<const c10::Error*>(&e)) return c->what_without_backtrace();
  return e.what();
}

}  // namespace

PeerWatch::PeerWatch(c10::intrusive_ptr<c10d::Store> store, int rank, int world_size, std::string program)
    : store_(std::move(store)), rank_(rank), world_size_(world_size), program_(std::move(program)) {
  store_->add(key("hb/" + std::to_string(rank_)), 1);
  thread_ = std::thread([this] { loop(); });
}

PeerWatch::~PeerWatch() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

std::string PeerWatch::key(const std::string& name) const { return "episodic/" + name; }

void PeerWatch::die(const std::string& message) {
  std::fprintf(stderr, "%s: error: %s\n", program_.c_str(), message.c_str());
  std::fflush(stderr);
  std::fflush(stdout);
  // Another thread may sit in a collective; nothing can unwind it, and the
  // files written so far are whole (every file is written and renamed).
  std::_Exit(1);
}

void PeerWatch::loop() {
  std::vector<int64_t> last(world_size_, -1);
  std::vector<Clock::time_point> seen(world_size_, Clock::now());
  const std::string who = " of " + std::to_string(world_size_);
  while (!stop_) {
    std::this_thread::sleep_for(kBeat);
    if (stop_) break;
    try {
      store_->add(key("hb/" + std::to_string(rank_)), 1);
      if (store_->add(key("failed"), 0) > 0 && !failing_) {
        for (int r = 0; r < world_size_; ++r) {
          if (r == rank_ || !store_->check({key("error/" + std::to_string(r))})) continue;
          const std::string msg = text(store_->get(key("error/" + std::to_string(r))));
          // The store dies with rank 0: let the third and further ranks read it.
          if (rank_ == 0 && world_size_ > 2) std::this_thread::sleep_for(2 * kBeat);
          die("rank " + std::to_string(r) + who + " failed: " + msg);
        }
      }
      const double limit = suspect_ ? kSuspectTimeoutS : kHeartbeatTimeoutS;
      for (int r = 0; r < world_size_; ++r) {
        if (r == rank_) continue;
        const int64_t v = store_->add(key("hb/" + std::to_string(r)), 0);
        if (v != last[r]) {
          last[r] = v;
          seen[r] = Clock::now();
          continue;
        }
        if (failing_ || store_->check({key("done/" + std::to_string(r))})) continue;
        const double quiet = seconds_since(seen[r]);
        if (quiet < limit) continue;
        char buf[64];
        std::snprintf(buf, sizeof buf, "%.0f", quiet);
        const std::string msg = "stopped responding: no heartbeat for " + std::string(buf) +
                                " s (the process was killed or crashed, or its machine is unreachable)";
        try {  // tell the other ranks whom the run lost
          store_->set(key("error/" + std::to_string(r)), bytes(msg));
          store_->add(key("failed"), 1);
        } catch (const std::exception&) {
        }
        if (rank_ == 0 && world_size_ > 2) std::this_thread::sleep_for(2 * kBeat);
        die("rank " + std::to_string(r) + who + " " + msg);
      }
    } catch (const std::exception& e) {
      if (stop_ || failing_) break;
      die("lost the connection to rank 0" + who +
          " (it serves the rendezvous store): rank 0 exited or its machine is unreachable (" + what_of(e) +
          ")");
    }
  }
}

void PeerWatch::report_failure(const std::string& what) {
  if (failing_.exchange(true)) return;
  try {
    store_->set(key("error/" + std::to_string(rank_)), bytes(what));
    store_->add(key("failed"), 1);
  } catch (const std::exception&) {
    return;  // the store is gone: the others find out by themselves
  }
  if (rank_ == 0) std::this_thread::sleep_for(2 * kBeat + std::chrono::milliseconds(500));
}

std::string PeerWatch::explain_failure(const std::string& op, const std::string& what) {
  suspect_ = true;
  const auto start = Clock::now();
  while (seconds_since(start) < kHeartbeatTimeoutS + 2 && !stop_)
    std::this_thread::sleep_for(std::chrono::milliseconds(100));  // the watch thread decides
  suspect_ = false;
  return "rank " + std::to_string(rank_) + " of " + std::to_string(world_size_) + ": " + op +
         " failed: " + what;
}

void PeerWatch::wait_for_all(const std::string& tag, const std::string& doing) {
  const std::string k = key("ready/" + tag);
  store_->add(k, 1);
  const auto start = Clock::now();
  bool told = false;
  while (store_->add(k, 0) < world_size_) {
    if (!told && seconds_since(start) > 5) {
      std::fprintf(stderr, "rank %d: waiting for the other ranks to %s\n", rank_, doing.c_str());
      told = true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

void PeerWatch::finish() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  try {
    store_->set(key("done/" + std::to_string(rank_)), bytes("1"));
    store_->add(key("done"), 1);
    if (rank_ != 0) return;
    const auto start = Clock::now();
    while (store_->add(key("done"), 0) < world_size_ && seconds_since(start) < 30)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
  } catch (const std::exception&) {
    // The run ended; a store that went away first changes nothing.
  }
}

}  // namespace episodic

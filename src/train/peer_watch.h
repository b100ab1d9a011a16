// episodic/train/peer_watch.h — a data-parallel run stops within seconds
// when one of its ranks dies, naming the rank and, when it could say, its error.
//
// Usage (DataParallel does this on every rank, after the rendezvous):
//   episodic::PeerWatch watch(store, rank, world_size);  // heartbeat thread starts
//   try { ... } catch (const std::exception& e) { watch.report_failure(e.what()); throw; }
//   watch.wait_for_all("data", "open their training data");  // no timeout, but watched
//   std::string why = watch.explain_failure("all-reduce", e.what());  // a collective failed
//   watch.finish();                                       // clean end of the run
//
// How: through the rendezvous store (c10d TCPStore served by rank 0) every
// rank's thread bumps its heartbeat counter every second and reads the
// others'. A rank whose counter stands still for kHeartbeatTimeoutS seconds
// is dead (kill -9, a crash, its machine gone); a rank that fails with an
// error stores the message first (report_failure). On either, every other
// rank prints `<program>: error: rank R of W ...` to stderr and ends with
// exit status 1 at once — its main thread may be blocked inside a
// collective that would only time out after minutes. When rank 0 (the store's
// server) dies, the others lose the store and say so. Rank 0, when failing,
// keeps the store up for two more seconds so that the others read why.
// The store connection passed in should be the watch's own TCPStore client:
// the watch thread and the caller share it (TCPStore serialises operations),
// and a long blocking wait() by someone else on it would stall the heartbeat.
// Thread-safety: the public methods are called from one thread (the
// training thread); the watch thread only touches the store and stderr.
#pragma once

#include <c10/util/intrusive_ptr.h>

#include <atomic>
#include <memory>
#include <string>
#include <thread>

namespace c10d {
class Store;
}

namespace episodic {

class PeerWatch {
 public:
  /// A rank whose heartbeat stands still this long is taken for dead.
  static constexpr double kHeartbeatTimeoutS = 10;
  /// After a failed collective, a heartbeat still this long already counts.
  static constexpr double kSuspectTimeoutS = 3;

  /// `program` starts the error line the watch prints ("episodic train").
  PeerWatch(c10::intrusive_ptr<c10d::Store> store, int rank, int world_size,
            std::string program = "episodic train");
  /// Stops the thread (without the end-of-run handshake of finish()).
  ~PeerWatch();
  PeerWatch(const PeerWatch&) = delete;
  PeerWatch& operator=(const PeerWatch&) = delete;

  /// This rank failed with `what`: the other ranks print it and stop. Returns
  /// after about two seconds on rank 0 (so they can read it), at once elsewhere.
  void report_failure(const std::string& what);
  /// A collective of this rank failed with `what`: gives the watch thread up
  /// to kHeartbeatTimeoutS + 2 s to find the rank that died (it then ends the
  /// process with that diagnosis); returns the message to throw when it finds
  /// none.
  std::string explain_failure(const std::string& op, const std::string& what);
  /// Blocks until every rank called wait_for_all(tag) — without a timeout,
  /// since a dead rank ends the wait through the heartbeat. After 5 s prints
  /// once "rank R: waiting for the other ranks to <doing>".
  void wait_for_all(const std::string& tag, const std::string& doing);
  /// End of a successful run: stops the heartbeat, and on rank 0 waits (at
  /// most 30 s) until every rank stopped watching before the store goes.
  void finish();

 private:
  void loop();
  [[noreturn]] void die(const std::string& message);
  std::string key(const std::string& name) const;

  c10::intrusive_ptr<c10d::Store> store_;
  int rank_, world_size_;
  std::string program_;
  std::atomic<bool> stop_{false}, suspect_{false}, failing_{false};
  std::thread thread_;
};

}  // namespace episodic

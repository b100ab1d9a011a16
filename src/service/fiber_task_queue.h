// episodic/service/fiber_task_queue.h — cpp-httplib's task queue on fibers:
// many connections on a few worker threads, a connection that waits for news
// parked off its worker instead of holding it.
//
// Usage:
//   episodic::service::SeqNotifier news;  // outlives every queue that parks on it
//   svr.new_task_queue = [] { return new episodic::service::FiberTaskQueue({/*threads=*/2}); };
//   // in a handler or content provider, i.e. inside a task of that queue:
//   auto r = news.wait(last, std::chrono::steady_clock::now() + std::chrono::seconds(1));
//   // anywhere, once the log reached sequence number n:
//   news.publish(n);
//
// cpp-httplib runs a whole connection (every request on it, and a chunked
// answer's content provider) as one task that must block to wait. Here each
// task is a fiber: a user-mode context with its own stack, run by one of a
// fixed pool of worker threads. A task runs on its worker until it ends or
// calls SeqNotifier::wait; a waiting task is *parked* and holds no worker
// until the notifier passes the sequence number it waits for, its deadline
// passes or the queue shuts down. It then resumes, possibly on another
// worker. Everything else a task does (socket I/O, a model forward, a
// condition variable) blocks its worker exactly as on a thread pool.
//
// Contract for code that calls wait() inside a task: hold no mutex across it,
// and keep no thread_local state (nor a pointer to one) across it, since the
// task may resume on another thread (errno is fine: it is read anew). Code
// that never waits (a recall, an encode with libtorch and OpenMP) never
// changes thread mid-call.
//
// Thread-safety: enqueue() and shutdown() are called by the HTTP library's
// listening thread; SeqNotifier is safe from any thread, inside a task or not.
#pragma once

#include <httplib.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace episodic::service {

class FiberTaskQueue;

/// A sequence number that only grows (the event log's last seq), and waits
/// for it to pass a value: parked inside a FiberTaskQueue task, blocking the
/// thread elsewhere.
class SeqNotifier {
 public:
  enum class Wake {
    kNewer,     ///< value() > after
    kTimeout,   ///< the deadline passed first
    kShutdown,  ///< close() was called or the task's queue is shutting down: finish
  };
  SeqNotifier() = default;
  SeqNotifier(const SeqNotifier&) = delete;
  SeqNotifier& operator=(const SeqNotifier&) = delete;

  /// Raises the value to `seq` (a smaller one is ignored) and wakes whoever
  /// waits for less.
  void publish(int64_t seq);
  int64_t value() const { return seq_.load(); }
  /// Wakes every waiter with kShutdown, now and from now on (server stop).
  void close();
  bool closed() const { return closed_.load(); }
  /// Returns once value() > after, or at `deadline`. Inside a task of a
  /// FiberTaskQueue the task is parked meanwhile (see the file comment).
  Wake wait(int64_t after, std::chrono::steady_clock::time_point deadline);

 private:
  friend class FiberTaskQueue;
  void subscribe(FiberTaskQueue* q);
  void unsubscribe(FiberTaskQueue* q);

  void wake_all();

  std::atomic<int64_t> seq_{0};
  std::atomic<bool> closed_{false};
  std::mutex mu_;
  std::condition_variable cv_;           // waiting threads (outside a queue)
  std::vector<FiberTaskQueue*> queues_;  // queues with a task parked here once
};

struct FiberTaskQueueOptions {
  /// Worker threads running the tasks (the serve pool, --threads).
  size_t threads = 8;
  /// Address space reserved for each task's stack, with a guard page below
  /// it. Pages are committed only when touched, so 8 MiB — the stack a
  /// worker thread has — costs memory for what a task uses, and code that
  /// ran on a worker thread (video decoding, libtorch) cannot overflow here.
  /// Up to `threads` stacks of ended tasks are kept for new ones.
  size_t stack_bytes = size_t{8} << 20;
};

class FiberTaskQueue : public httplib::TaskQueue {
 public:
  /// Starts the workers. Throws episodic::Error for threads == 0.
  explicit FiberTaskQueue(const FiberTaskQueueOptions& options);
  /// Shuts down if shutdown() was not called.
  ~FiberTaskQueue() override;
  FiberTaskQueue(const FiberTaskQueue&) = delete;
  FiberTaskQueue& operator=(const FiberTaskQueue&) = delete;

  /// Runs `fn` as a new task (first come, first run). Not after shutdown().
  void enqueue(std::function<void()> fn) override;
  /// Wakes every parked task (their wait() returns kShutdown and so does
  /// every later one), waits for every task to end and joins the workers.
  void shutdown() override;

  /// Tasks started and not ended (running, runnable or parked).
  size_t live() const;
  /// Tasks parked right now.
  size_t parked() const;

  struct Fiber;

 private:
  friend class SeqNotifier;
  void work();
  void run(Fiber* f);
  void park_done(Fiber* f);  // on the worker, after `f` switched off its stack
  void on_publish(const SeqNotifier* n);

  const FiberTaskQueueOptions options_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Fiber*> ready_;  // new tasks and woken fibers, in order
  std::vector<Fiber*> parked_;
  std::vector<void*> free_stacks_;  // stacks of ended tasks, at most `threads`
  size_t live_ = 0;
  bool stopping_ = false;
  std::mutex sub_mu_;  // before a notifier's mu_, never inside mu_
  std::vector<SeqNotifier*> subscribed_;
  std::vector<std::thread> workers_;
};

}  // namespace episodic::service

#include "service/fiber_task_queue.h"

#include <sys/mman.h>
#include <ucontext.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>

#include "util/error.h"

namespace episodic::service {

using Clock = std::chrono::steady_clock;

struct FiberTaskQueue::Fiber {
  enum class State { kNew, kRunning, kParking, kDone };
  std::function<void()> fn;
  State state = State::kNew;
  ucontext_t ctx{};
  ucontext_t* worker = nullptr;  // the context of the worker running it now
  char* map = nullptr;           // guard page + stack; nullptr: runs on the worker's stack
  size_t map_bytes = 0;
  // Set by wait() before the switch, read by the worker after it.
  SeqNotifier* notifier = nullptr;
  int64_t after = 0;
  Clock::time_point deadline;
  SeqNotifier::Wake wake = SeqNotifier::Wake::kNewer;
};

namespace {

using Fiber = FiberTaskQueue::Fiber;

// The fiber the calling worker runs; nullptr on any other thread (and in a
// task run on its worker's stack). Read only through current_fiber(), which
// is never inlined, so no caller keeps one thread's address across a switch.
thread_local Fiber* tls_current = nullptr;

__attribute__((noinline)) Fiber* current_fiber() {
  asm volatile("" ::: "memory");
  return tls_current;
}

// makecontext passes ints: the fiber's address in two halves.
void fiber_main(unsigned lo, unsigned hi) {
  Fiber* f = reinterpret_cast<Fiber*>((static_cast<uintptr_t>(hi) << 32) | lo);
  try {
    f->fn();
  } catch (...) {  // the HTTP library answers its own errors; nothing may unwind past here
  }
  f->fn = nullptr;
  f->state = Fiber::State::kDone;
  setcontext(f->worker);  // the worker that runs it now; never returns
}

}  // namespace

// ---- SeqNotifier ---------------------------------------------------------------

void SeqNotifier::publish(int64_t seq) {
  int64_t v = seq_.load();
  while (v < seq && !seq_.compare_exchange_weak(v, seq)) {
  }
  if (v < seq) wake_all();
}

void SeqNotifier::close() {
  closed_ = true;
  wake_all();
}

void SeqNotifier::wake_all() {
  std::lock_guard<std::mutex> lk(mu_);
  cv_.notify_all();
  for (FiberTaskQueue* q : queues_) q->on_publish(this);
}

SeqNotifier::Wake SeqNotifier::wait(int64_t after, Clock::time_point deadline) {
  if (closed()) return Wake::kShutdown;
  if (value() > after) return Wake::kNewer;
  Fiber* f = current_fiber();
  if (f == nullptr) {
    std::unique_lock<std::mutex> lk(mu_);
    cv_.wait_until(lk, deadline, [&] { return closed() || value() > after; });
    return closed() ? Wake::kShutdown : value() > after ? Wake::kNewer : Wake::kTimeout;
  }
  f->notifier = this;
  f->after = after;
  f->deadline = deadline;
  f->state = Fiber::State::kParking;
  // The worker registers the fiber as parked once it is off this stack
  // (FiberTaskQueue::park_done), so a wake can never resume a running stack.
  swapcontext(&f->ctx, f->worker);
  return f->wake;
}

void SeqNotifier::subscribe(FiberTaskQueue* q) {
  std::lock_guard<std::mutex> lk(mu_);
  if (std::find(queues_.begin(), queues_.end(), q) == queues_.end()) queues_.push_back(q);
}

void SeqNotifier::unsubscribe(FiberTaskQueue* q) {
  std::lock_guard<std::mutex> lk(mu_);
  queues_.erase(std::remove(queues_.begin(), queues_.end(), q), queues_.end());
}

// ---- FiberTaskQueue ------------------------------------------------------------
//
// Locks, in the order they may nest: sub_mu_, then a notifier's mu_, then mu_.
// A fiber is in exactly one place at a time: ready_, parked_, or on a worker.

FiberTaskQueue::FiberTaskQueue(const FiberTaskQueueOptions& options) : options_(options) {
  if (options_.threads == 0) throw Error("a fiber task queue needs at least one worker thread");
  workers_.reserve(options_.threads);
  for (size_t i = 0; i < options_.threads; ++i) workers_.emplace_back([this] { work(); });
}

FiberTaskQueue::~FiberTaskQueue() { shutdown(); }

void FiberTaskQueue::enqueue(std::function<void()> fn) {
  auto* f = new Fiber;
  f->fn = std::move(fn);
  {
    std::lock_guard<std::mutex> lk(mu_);
    EPISODIC_CHECK(!stopping_, "a task enqueued after shutdown");
    ++live_;
    ready_.push_back(f);
  }
  cv_.notify_one();
}

void FiberTaskQueue::shutdown() {
  {
    std::lock_guard<std::mutex> lk(mu_);
    stopping_ = true;
    for (Fiber* f : parked_) {
      f->wake = SeqNotifier::Wake::kShutdown;
      ready_.push_back(f);
    }
    parked_.clear();
  }
  cv_.notify_all();
  for (auto& t : workers_)
    if (t.joinable()) t.join();
  {
    std::lock_guard<std::mutex> lk(sub_mu_);
    for (SeqNotifier* n : subscribed_) n->unsubscribe(this);
    subscribed_.clear();
  }
  const size_t page = static_cast<size_t>(::sysconf(_SC_PAGESIZE));
  const size_t bytes = (options_.stack_bytes + page - 1) / page * page + page;
  std::lock_guard<std::mutex> lk(mu_);
  for (void* m : free_stacks_) ::munmap(m, bytes);
  free_stacks_.clear();
}

size_t FiberTaskQueue::live() const {
  std::lock_guard<std::mutex> lk(mu_);
  return live_;
}

size_t FiberTaskQueue::parked() const {
  std::lock_guard<std::mutex> lk(mu_);
  return parked_.size();
}

void FiberTaskQueue::work() {
  std::unique_lock<std::mutex> lk(mu_);
  for (;;) {
    // Parked fibers whose deadline passed (all of them when stopping).
    const auto now = Clock::now();
    auto next = Clock::time_point::max();
    for (size_t i = 0; i < parked_.size();) {
      Fiber* f = parked_[i];
      if (stopping_ || f->deadline <= now) {
        f->wake = stopping_ ? SeqNotifier::Wake::kShutdown : SeqNotifier::Wake::kTimeout;
        ready_.push_back(f);
        parked_[i] = parked_.back();
        parked_.pop_back();
      } else {
        next = std::min(next, f->deadline);
        ++i;
      }
    }
    if (!ready_.empty()) {
      Fiber* f = ready_.front();
      ready_.pop_front();
      if (!ready_.empty()) cv_.notify_one();  // more work: another idle worker takes it
      lk.unlock();
      run(f);
      lk.lock();
      continue;
    }
    if (stopping_ && live_ == 0) break;
    if (next == Clock::time_point::max()) cv_.wait(lk);
    else cv_.wait_until(lk, next);
  }
}

void FiberTaskQueue::run(Fiber* f) {
  if (f->state == Fiber::State::kNew) {
    const size_t page = static_cast<size_t>(::sysconf(_SC_PAGESIZE));
    const size_t stack = (options_.stack_bytes + page - 1) / page * page;
    void* m = MAP_FAILED;
    {
      std::lock_guard<std::mutex> lk(mu_);
      if (!free_stacks_.empty()) {
        m = free_stacks_.back();
        free_stacks_.pop_back();
      }
    }
    if (m == MAP_FAILED) {
      m = ::mmap(nullptr, stack + page, PROT_READ | PROT_WRITE,
                 MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE | MAP_STACK, -1, 0);
      if (m != MAP_FAILED && ::mprotect(m, page, PROT_NONE) != 0) {
        ::munmap(m, stack + page);
        m = MAP_FAILED;
      }
    }
    if (m != MAP_FAILED) {
      f->map = static_cast<char*>(m);
      f->map_bytes = stack + page;
      getcontext(&f->ctx);
      f->ctx.uc_stack.ss_sp = f->map + page;
      f->ctx.uc_stack.ss_size = stack;
      f->ctx.uc_link = nullptr;
      const auto p = reinterpret_cast<uintptr_t>(f);
      makecontext(&f->ctx, reinterpret_cast<void (*)()>(fiber_main), 2, static_cast<unsigned>(p),
                  static_cast<unsigned>(p >> 32));
    } else {
      // No address space for a stack: run the task to its end on this
      // worker, where wait() blocks the thread instead of parking.
      try {
        f->fn();
      } catch (...) {
      }
      f->state = Fiber::State::kDone;
    }
  }
  if (f->state != Fiber::State::kDone) {
    ucontext_t self;
    f->worker = &self;
    f->state = Fiber::State::kRunning;
    tls_current = f;
    swapcontext(&self, &f->ctx);
    tls_current = nullptr;
  }
  if (f->state == Fiber::State::kParking) {
    park_done(f);
    return;
  }
  char* unused = f->map;
  const size_t unused_bytes = f->map_bytes;
  delete f;
  {
    std::lock_guard<std::mutex> lk(mu_);
    // Kept for the next task (a connection is a few requests; mapping and
    // unmapping a stack for each costs more than answering /health).
    if (unused && free_stacks_.size() < options_.threads) {
      free_stacks_.push_back(unused);
      unused = nullptr;
    }
    if (--live_ == 0 && stopping_) cv_.notify_all();
  }
  if (unused) ::munmap(unused, unused_bytes);
}

void FiberTaskQueue::park_done(Fiber* f) {
  SeqNotifier* n = f->notifier;
  {
    std::lock_guard<std::mutex> lk(sub_mu_);
    if (std::find(subscribed_.begin(), subscribed_.end(), n) == subscribed_.end()) {
      subscribed_.push_back(n);
      n->subscribe(this);
    }
  }
  std::lock_guard<std::mutex> lk(mu_);
  // Whatever happened while the fiber was switching off its stack.
  if (stopping_ || n->closed()) f->wake = SeqNotifier::Wake::kShutdown;
  else if (n->value() > f->after) f->wake = SeqNotifier::Wake::kNewer;
  else if (f->deadline <= Clock::now()) f->wake = SeqNotifier::Wake::kTimeout;
  else {
    parked_.push_back(f);
    cv_.notify_one();  // an idle worker recomputes the next deadline
    return;
  }
  ready_.push_back(f);
}

void FiberTaskQueue::on_publish(const SeqNotifier* n) {
  std::lock_guard<std::mutex> lk(mu_);
  const int64_t v = n->value();
  const bool closed = n->closed();
  size_t woken = 0;
  for (size_t i = 0; i < parked_.size();) {
    Fiber* f = parked_[i];
    if (f->notifier == n && (closed || v > f->after)) {
      f->wake = closed ? SeqNotifier::Wake::kShutdown : SeqNotifier::Wake::kNewer;
      ready_.push_back(f);
      parked_[i] = parked_.back();
      parked_.pop_back();
      ++woken;
    } else {
      ++i;
    }
  }
  if (woken == 1) cv_.notify_one();
  else if (woken > 1) cv_.notify_all();
}

}  // namespace episodic::service

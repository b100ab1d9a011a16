// episodic/stream/bounded_queue.h — a bounded FIFO between a frame reader and its consumer.
//
// Usage:
//   episodic::BoundedQueue<Frame> q(64, episodic::Overflow::kDropOldest);  // a live source
//   q.push(frame);                         // never blocks; a full queue drops its oldest item
//   Frame f;
//   if (q.pop(f, 0.1) == episodic::PopResult::kItem) ...;
//   q.dropped();                           // items dropped so far
//   q.close();                             // pop() drains what is left, then says kClosed
//
// kBlock (a file read at its own speed) makes push() wait for room instead:
// nothing is dropped and memory stays bounded either way. Thread-safety: any
// number of pushing and popping threads.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <mutex>

namespace episodic {

enum class Overflow {
  kBlock,       ///< push waits until there is room (or the queue is closed)
  kDropOldest,  ///< push drops the oldest item and counts it
};

enum class PopResult { kItem, kTimeout, kClosed };

template <class T>
class BoundedQueue {
 public:
  BoundedQueue(size_t capacity, Overflow overflow)
      : capacity_(capacity < 1 ? 1 : capacity), overflow_(overflow) {}

  /// False when the queue is closed (the item is not stored).
  bool push(T item) {
    std::unique_lock<std::mutex> lock(mu_);
    if (overflow_ == Overflow::kBlock)
      not_full_.wait(lock, [&] { return closed_ || items_.size() < capacity_; });
    if (closed_) return false;
    if (items_.size() >= capacity_) {
      items_.pop_front();
      ++dropped_;
    }
    items_.push_back(std::move(item));
    not_empty_.notify_one();
    return true;
  }

  /// Waits up to timeout_s for an item. After close(), the items still held
  /// are returned first.
  PopResult pop(T& out, double timeout_s) {
    std::unique_lock<std::mutex> lock(mu_);
    const auto pred = [&] { return closed_ || !items_.empty(); };
    if (!not_empty_.wait_for(lock, std::chrono::duration<double>(timeout_s), pred))
      return PopResult::kTimeout;
    if (items_.empty()) return PopResult::kClosed;
    out = std::move(items_.front());
    items_.pop_front();
    not_full_.notify_one();
    return PopResult::kItem;
  }

  /// No more pushes; wakes every waiting thread.
  void close() {
    std::lock_guard<std::mutex> lock(mu_);
    closed_ = true;
    not_empty_.notify_all();
    not_full_.notify_all();
  }
  /// Closes and forgets what is held (a consumer that stops early).
  void close_and_clear() {
    std::lock_guard<std::mutex> lock(mu_);
    closed_ = true;
    items_.clear();
    not_empty_.notify_all();
    not_full_.notify_all();
  }

  int64_t dropped() const {
    std::lock_guard<std::mutex> lock(mu_);
    return dropped_;
  }
  size_t size() const {
    std::lock_guard<std::mutex> lock(mu_);
    return items_.size();
  }
  size_t capacity() const { return capacity_; }

 private:
  const size_t capacity_;
  const Overflow overflow_;
  mutable std::mutex mu_;
  std::condition_variable not_empty_, not_full_;
  std::deque<T> items_;
  bool closed_ = false;
  int64_t dropped_ = 0;
};

}  // namespace episodic

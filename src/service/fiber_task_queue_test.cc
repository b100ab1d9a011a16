// FiberTaskQueue and SeqNotifier: many tasks on two workers, parked tasks
// holding no worker, wakes by publish, deadline and shutdown, and publishes
// racing with parks. Every wait is bounded.
#include "service/fiber_task_queue.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <thread>

namespace episodic::service {
namespace {

using Clock = std::chrono::steady_clock;
using Wake = SeqNotifier::Wake;

FiberTaskQueueOptions two_workers() {
  FiberTaskQueueOptions o;
  o.threads = 2;
  o.stack_bytes = size_t{256} << 10;
  return o;
}

// Polls `done` every millisecond for up to `limit`; its last verdict.
template <class F>
bool eventually(F done, std::chrono::milliseconds limit = std::chrono::seconds(10)) {
  const auto t0 = Clock::now();
  while (!done()) {
    if (Clock::now() - t0 > limit) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return true;
}

TEST(FiberTaskQueue, RunsEveryTaskToItsEnd) {
  std::atomic<int> ran{0};
  FiberTaskQueue q(two_workers());
  for (int i = 0; i < 2000; ++i) q.enqueue([&] { ++ran; });
  q.shutdown();
  EXPECT_EQ(ran.load(), 2000);
  EXPECT_EQ(q.live(), 0u);
}

TEST(FiberTaskQueue, AThrowingTaskLeavesTheWorkersRunning) {
  std::atomic<int> ran{0};
  FiberTaskQueue q(two_workers());
  for (int i = 0; i < 10; ++i) q.enqueue([] { throw std::runtime_error("task failed"); });
  for (int i = 0; i < 10; ++i) q.enqueue([&] { ++ran; });
  q.shutdown();
  EXPECT_EQ(ran.load(), 10);
}

TEST(FiberTaskQueue, ParkedTasksHoldNoWorkerAndAPublishWakesThemAll) {
  SeqNotifier news;
  FiberTaskQueue q(two_workers());
  std::mutex mu;
  std::map<Wake, int> wakes;
  std::set<std::thread::id> resumed_on;
  for (int i = 0; i < 64; ++i)
    q.enqueue([&] {
      const Wake w = news.wait(0, Clock::now() + std::chrono::seconds(60));
      std::lock_guard<std::mutex> lk(mu);
      ++wakes[w];
      resumed_on.insert(std::this_thread::get_id());
    });
  ASSERT_TRUE(eventually([&] { return q.parked() == 64; })) << q.parked() << " parked";
  // Both workers are free: ordinary tasks run while the 64 stay parked.
  std::atomic<int> ran{0};
  for (int i = 0; i < 100; ++i) q.enqueue([&] { ++ran; });
  ASSERT_TRUE(eventually([&] { return ran == 100; }));
  EXPECT_EQ(q.parked(), 64u);

  news.publish(1);
  ASSERT_TRUE(eventually([&] { return q.live() == 0; })) << q.live() << " tasks left";
  EXPECT_EQ(wakes[Wake::kNewer], 64);
  EXPECT_LE(resumed_on.size(), 2u);
  q.shutdown();
}

TEST(FiberTaskQueue, ADeadlineWakesAParkedTask) {
  SeqNotifier news;
  FiberTaskQueue q(two_workers());
  std::promise<Wake> woke;
  const auto t0 = Clock::now();
  q.enqueue([&] { woke.set_value(news.wait(0, Clock::now() + std::chrono::milliseconds(50))); });
  auto f = woke.get_future();
  ASSERT_EQ(f.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_EQ(f.get(), Wake::kTimeout);
  EXPECT_GE(Clock::now() - t0, std::chrono::milliseconds(50));
  q.shutdown();
}

TEST(FiberTaskQueue, ShutdownWakesEveryParkedTask) {
  SeqNotifier news;
  auto q = std::make_unique<FiberTaskQueue>(two_workers());
  std::atomic<int> shut{0};
  for (int i = 0; i < 64; ++i)
    q->enqueue([&] {
      if (news.wait(0, Clock::now() + std::chrono::hours(1)) == Wake::kShutdown) ++shut;
      // A later wait in the same task returns at once.
      if (news.wait(0, Clock::now() + std::chrono::hours(1)) == Wake::kShutdown) ++shut;
    });
  ASSERT_TRUE(eventually([&] { return q->parked() == 64; }));
  auto done = std::async(std::launch::async, [&] { q->shutdown(); });
  ASSERT_EQ(done.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_EQ(shut.load(), 128);
}

TEST(FiberTaskQueue, CloseWakesParkedTasksAndThreads) {
  SeqNotifier news;
  FiberTaskQueue q(two_workers());
  std::atomic<int> shut{0};
  for (int i = 0; i < 8; ++i)
    q.enqueue([&] {
      if (news.wait(0, Clock::now() + std::chrono::hours(1)) == Wake::kShutdown) ++shut;
    });
  std::thread outside([&] {
    if (news.wait(0, Clock::now() + std::chrono::hours(1)) == Wake::kShutdown) ++shut;
  });
  ASSERT_TRUE(eventually([&] { return q.parked() == 8; }));
  news.close();
  outside.join();
  ASSERT_TRUE(eventually([&] { return q.live() == 0; }));
  EXPECT_EQ(shut.load(), 9);
  q.shutdown();
}

// Tasks waiting for each step of a sequence published as fast as possible:
// a publish between a task's check and its park must not be lost.
TEST(FiberTaskQueue, PublishesRacingWithParksAreNeverLost) {
  SeqNotifier news;
  FiberTaskQueue q(two_workers());
  constexpr int kTasks = 64, kSteps = 200;
  std::atomic<int> finished{0}, timeouts{0};
  for (int t = 0; t < kTasks; ++t)
    q.enqueue([&] {
      for (int64_t seen = 0; seen < kSteps;) {
        const Wake w = news.wait(seen, Clock::now() + std::chrono::seconds(30));
        if (w == Wake::kTimeout) ++timeouts;
        if (w != Wake::kNewer) break;
        seen = news.value();
      }
      ++finished;
    });
  std::thread publisher([&] {
    for (int64_t s = 1; s <= kSteps; ++s) {
      news.publish(s);
      if (s % 16 == 0) std::this_thread::yield();
    }
  });
  publisher.join();
  ASSERT_TRUE(eventually([&] { return finished == kTasks; }, std::chrono::seconds(20)))
      << finished << " of " << kTasks << " tasks saw the last step";
  EXPECT_EQ(timeouts.load(), 0);
  q.shutdown();
}

TEST(SeqNotifier, WaitsOnAThreadOutsideAQueue) {
  SeqNotifier news;
  EXPECT_EQ(news.wait(0, Clock::now() + std::chrono::milliseconds(10)), Wake::kTimeout);
  std::thread t([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    news.publish(3);
  });
  EXPECT_EQ(news.wait(0, Clock::now() + std::chrono::seconds(10)), Wake::kNewer);
  t.join();
  EXPECT_EQ(news.value(), 3);
  news.publish(2);  // smaller: ignored
  EXPECT_EQ(news.value(), 3);
  EXPECT_EQ(news.wait(2, Clock::now()), Wake::kNewer);
}

// A task may use most of its stack (deep recursion, large frames).
int deep(int n, volatile char* sink) {
  char frame[1024];
  std::memset(frame, n & 0x7f, sizeof frame);
  sink[0] = frame[n % sizeof frame];
  return n == 0 ? frame[0] : deep(n - 1, sink) + frame[1];
}

TEST(FiberTaskQueue, ATaskCanUseItsStack) {
  FiberTaskQueue q(two_workers());  // 256 KiB stacks
  std::atomic<int> r{-1};
  q.enqueue([&] {
    volatile char sink[1];
    r = deep(150, sink);  // ~150 KiB of frames
  });
  q.shutdown();
  EXPECT_GE(r.load(), 0);
}

}  // namespace
}  // namespace episodic::service

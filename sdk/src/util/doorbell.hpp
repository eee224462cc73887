// SPDX-License-Identifier: Apache-2.0
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>

namespace hmdtrack::detail {

/// One thread waits here for "something happened" from several producers (a frame queued, an encoder
/// run done, a queue closed) without knowing which: it reads rings(), looks at everything, and if
/// there was nothing to do waits until rings() moves past what it read — so a ring between its look
/// and its wait is never missed. Ringing costs a lock and, only when the thread sleeps, a wake-up.
class Doorbell {
 public:
  void ring() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      rings_.fetch_add(1, std::memory_order_release);
    }
    cv_.notify_one();
  }

  std::uint64_t rings() const { return rings_.load(std::memory_order_acquire); }

  /// Waits until rings() != `seen`, at most `timeout`; the first `spin` of it without sleeping
  /// (yielding the core), as BoundedQueue::pop does. False on timeout.
  bool wait(std::uint64_t seen, std::chrono::nanoseconds timeout, std::chrono::nanoseconds spin = {}) {
    if (spin.count() > 0) {
      const auto until = std::chrono::steady_clock::now() + spin;
      while (rings() == seen && std::chrono::steady_clock::now() < until) std::this_thread::yield();
    }
    std::unique_lock<std::mutex> lock(mutex_);
    return cv_.wait_for(lock, timeout, [&] { return rings_.load(std::memory_order_relaxed) != seen; });
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::atomic<std::uint64_t> rings_{0};
};

}  // namespace hmdtrack::detail

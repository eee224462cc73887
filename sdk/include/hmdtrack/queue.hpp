// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief A bounded queue between two threads of the pipeline, with a named drop policy and counters
/// of what it dropped (Monado's u_sink_queue, depthai's LockingQueue).
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

namespace hmdtrack {

/// @brief What a full queue does with one more item.
enum class DropPolicy : std::uint8_t {
  block,        ///< the producer waits for room (deterministic replay: nothing is ever dropped)
  drop_oldest,  ///< the oldest item is dropped to make room (a live camera stream)
  keep_latest,  ///< everything queued is dropped: only the newest item is kept (a latest-value view)
};

const char* to_string(DropPolicy policy);

/// @brief Fixed capacity, allocation-free after construction (a ring of T), safe for any number of
/// producers and consumers. close() wakes every waiter: push() then refuses, pop() drains what is
/// left and then reports the end.
template <typename T>
class BoundedQueue {
 public:
  BoundedQueue(std::size_t capacity, DropPolicy policy) : ring_(capacity == 0 ? 1 : capacity), policy_(policy) {}

  /// Adds an item; with `block`, waits for room. Returns false when the queue is closed (the item is
  /// then not taken).
  bool push(T item) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (policy_ == DropPolicy::block) {
      not_full_.wait(lock, [&] { return closed_ || size_ < ring_.size(); });
    }
    if (closed_) return false;
    if (policy_ == DropPolicy::keep_latest) {
      dropped_ += size_;
      while (size_ > 0) pop_front_locked();
    } else if (size_ == ring_.size()) {  // drop_oldest
      pop_front_locked();
      ++dropped_;
    }
    ring_[(head_ + size_) % ring_.size()] = std::move(item);
    ++size_;
    ++pushed_;
    available_.store(true, std::memory_order_release);
    lock.unlock();
    not_empty_.notify_one();
    return true;
  }

  /// The oldest item; waits at most `timeout`. Empty on timeout, and once the queue is closed and
  /// drained (check closed() to tell the two apart). With `spin`, an empty queue is first watched for
  /// that long without sleeping (yielding the core): a hand-over that comes within it costs neither
  /// side a sleep and a wake-up, which on a busy or virtualized machine take tens of microseconds.
  template <typename Rep, typename Period>
  std::optional<T> pop(std::chrono::duration<Rep, Period> timeout, std::chrono::nanoseconds spin = {}) {
    if (spin.count() > 0 && !available_.load(std::memory_order_acquire)) {
      const auto until = std::chrono::steady_clock::now() + spin;
      while (!available_.load(std::memory_order_acquire) && std::chrono::steady_clock::now() < until) {
        std::this_thread::yield();
      }
    }
    std::unique_lock<std::mutex> lock(mutex_);
    if (!not_empty_.wait_for(lock, timeout, [&] { return closed_ || size_ > 0; }) || size_ == 0) {
      return std::nullopt;
    }
    return take_front(lock);
  }

  /// The oldest item if there is one, without waiting (pop() with a zero timeout would still make a
  /// timed futex wait on an empty queue, and be switched out for it: microseconds each, per call).
  std::optional<T> try_pop() {
    if (!available_.load(std::memory_order_acquire)) return std::nullopt;
    std::unique_lock<std::mutex> lock(mutex_);
    if (size_ == 0) return std::nullopt;
    return take_front(lock);
  }

  void close() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      closed_ = true;
      available_.store(true, std::memory_order_release);  // a spinning pop() goes to look
    }
    not_empty_.notify_all();
    not_full_.notify_all();
  }

  bool closed() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return closed_;
  }
  std::size_t size() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return size_;
  }
  std::size_t capacity() const { return ring_.size(); }
  DropPolicy policy() const { return policy_; }
  /// Items the policy dropped.
  std::uint64_t dropped() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return dropped_;
  }
  std::uint64_t pushed() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return pushed_;
  }

 private:
  std::optional<T> take_front(std::unique_lock<std::mutex>& lock) {
    std::optional<T> item(std::move(ring_[head_]));
    pop_front_locked();
    lock.unlock();
    not_full_.notify_one();
    return item;
  }

  void pop_front_locked() {
    ring_[head_] = T();  // release what the slot held (a frame goes back to its pool)
    head_ = (head_ + 1) % ring_.size();
    --size_;
    available_.store(size_ > 0 || closed_, std::memory_order_release);
  }

  std::vector<T> ring_;
  DropPolicy policy_;
  std::size_t head_ = 0;
  std::size_t size_ = 0;
  bool closed_ = false;
  std::atomic<bool> available_{false};  ///< size_ > 0 || closed_, for pop()'s spin (written under the lock)
  std::uint64_t dropped_ = 0;
  std::uint64_t pushed_ = 0;
  mutable std::mutex mutex_;
  std::condition_variable not_empty_;
  std::condition_variable not_full_;
};

}  // namespace hmdtrack

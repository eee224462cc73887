// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief The frame record every capture source produces, and the pool of refcounted buffers it lives
/// in (Monado's xrt_frame, depthai's Buffer): no allocation per frame once a pool is made.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include "hmdtrack/types.hpp"

namespace hmdtrack {

/// @brief One camera frame: where its pixels are and when and by whom it was captured.
struct Frame {
  Timestamp host_ns = 0;        ///< host monotonic clock (CLOCK_MONOTONIC) at capture
  Timestamp device_ns = 0;      ///< the device's own timestamp, when it has one (else = host_ns)
  std::uint64_t sequence = 0;   ///< per source, increasing by one per frame produced (gaps = drops)
  CameraRole role = CameraRole::mouth;
  PixelFormat format = PixelFormat::gray8;
  int width = 0;
  int height = 0;
  int stride = 0;               ///< bytes from one row to the next
  const std::uint8_t* data = nullptr;
};

class FramePool;

/// @brief A counted reference to a frame in a pool's buffer (or in memory a source lent, such as a
/// V4L2 mmap buffer or a numpy array): copying it adds a reference; when the last one goes, the buffer
/// returns to its pool or the lender's release function runs. Copies and releases never allocate.
class FrameRef {
 public:
  FrameRef() = default;
  FrameRef(const FrameRef& other) noexcept;
  FrameRef(FrameRef&& other) noexcept;
  FrameRef& operator=(const FrameRef& other) noexcept;
  FrameRef& operator=(FrameRef&& other) noexcept;
  ~FrameRef();

  explicit operator bool() const { return slot_ != nullptr; }
  const Frame& operator*() const;
  const Frame* operator->() const { return &**this; }
  /// The writable pixels of a pool frame (for the source filling it), null for lent memory.
  std::uint8_t* mutable_data();
  Frame& header();  ///< the source's access to the record while it fills it
  void reset() noexcept;

  struct Slot;  ///< internal: the record, its refcount and who takes it back

 private:
  friend class FramePool;
  friend FrameRef lend_frame(const Frame&, void (*)(void*), void*);
  explicit FrameRef(Slot* slot) : slot_(slot) {}
  Slot* slot_ = nullptr;
};

/// Wraps memory the caller owns as a frame: `release(context)` runs when the last reference goes.
/// Allocates the small record; sources on the hot path lend through a FramePool instead
/// (FramePool::lend), which does not.
FrameRef lend_frame(const Frame& frame, void (*release)(void* context), void* context);

/// @brief A fixed set of frame buffers of one maximum size. acquire() hands out a free one or nothing
/// (the caller counts that as a drop: a pool never grows, librealsense's frame archive does likewise).
/// Thread-safe; the pool must outlive every reference it handed out (two-phase teardown).
class FramePool {
 public:
  /// `bytes_per_buffer` 0 makes a pool of records only, for lend().
  FramePool(std::size_t buffers, std::size_t bytes_per_buffer);
  ~FramePool();
  FramePool(const FramePool&) = delete;
  FramePool& operator=(const FramePool&) = delete;

  /// A free buffer with its record reset, or an empty FrameRef when every buffer is in use.
  FrameRef acquire();
  /// A free record wrapping memory the caller owns (a V4L2 mmap buffer, a numpy array):
  /// `release(context)` runs when the last reference goes, and the record returns to the pool.
  /// When every record is in use, release runs at once and the result is empty (counted as exhausted).
  FrameRef lend(const Frame& frame, void (*release)(void* context), void* context);
  /// A free buffer holding a copy of `frame`: its record, and its pixels with the rows packed (stride = width ×
  /// bytes per pixel); with `y_plane`, a YUYV frame becomes its Y plane (gray8, the luma every other byte).
  /// Empty when every buffer is in use, as acquire(); throws Error when the pixels do not fit a buffer.
  FrameRef copy(const Frame& frame, bool y_plane = false);
  std::size_t capacity() const { return slots_.size(); }
  std::size_t bytes_per_buffer() const { return bytes_; }
  std::size_t in_use() const;
  /// How many acquire() calls found no free buffer.
  std::uint64_t exhausted() const { return exhausted_.load(std::memory_order_relaxed); }

 private:
  friend class FrameRef;
  void give_back(FrameRef::Slot* slot);

  std::size_t bytes_;
  std::vector<std::uint8_t> memory_;
  std::vector<std::unique_ptr<FrameRef::Slot>> slots_;
  mutable std::mutex mutex_;
  std::vector<FrameRef::Slot*> free_;  ///< capacity reserved up front: push/pop never allocate
  std::atomic<std::uint64_t> exhausted_{0};
};

}  // namespace hmdtrack

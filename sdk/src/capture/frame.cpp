// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/frame.hpp"

#include <cstring>
#include <string>
#include <utility>

#include "hmdtrack/error.hpp"

namespace hmdtrack {

struct FrameRef::Slot {
  Frame frame;
  std::atomic<int> refs{0};
  FramePool* pool = nullptr;       ///< pool frames go back here ...
  std::uint8_t* buffer = nullptr;  ///< ... and own these bytes
  void (*release)(void*) = nullptr;  ///< lent frames call this instead
  void* context = nullptr;
};

FrameRef::FrameRef(const FrameRef& other) noexcept : slot_(other.slot_) {
  if (slot_) slot_->refs.fetch_add(1, std::memory_order_relaxed);
}

FrameRef::FrameRef(FrameRef&& other) noexcept : slot_(std::exchange(other.slot_, nullptr)) {}

FrameRef& FrameRef::operator=(const FrameRef& other) noexcept {
  if (this != &other) {
    FrameRef copy(other);
    std::swap(slot_, copy.slot_);
  }
  return *this;
}

FrameRef& FrameRef::operator=(FrameRef&& other) noexcept {
  if (this != &other) {
    reset();
    slot_ = std::exchange(other.slot_, nullptr);
  }
  return *this;
}

FrameRef::~FrameRef() { reset(); }

void FrameRef::reset() noexcept {
  Slot* slot = std::exchange(slot_, nullptr);
  // acq_rel: whoever drops the last reference sees every write made through the others.
  if (slot == nullptr || slot->refs.fetch_sub(1, std::memory_order_acq_rel) != 1) return;
  if (slot->pool != nullptr) {
    if (slot->release != nullptr) std::exchange(slot->release, nullptr)(slot->context);
    slot->pool->give_back(slot);
  } else {
    if (slot->release != nullptr) slot->release(slot->context);
    delete slot;
  }
}

const Frame& FrameRef::operator*() const {
  if (!slot_) throw Error("FrameRef: empty reference");
  return slot_->frame;
}

std::uint8_t* FrameRef::mutable_data() { return slot_ ? slot_->buffer : nullptr; }

Frame& FrameRef::header() {
  if (!slot_) throw Error("FrameRef: empty reference");
  return slot_->frame;
}

FrameRef lend_frame(const Frame& frame, void (*release)(void*), void* context) {
  auto* slot = new FrameRef::Slot;
  slot->frame = frame;
  slot->release = release;
  slot->context = context;
  slot->refs.store(1, std::memory_order_relaxed);
  return FrameRef(slot);
}

FramePool::FramePool(std::size_t buffers, std::size_t bytes_per_buffer)
    : bytes_(bytes_per_buffer), memory_(buffers * bytes_per_buffer) {
  if (buffers == 0) throw Error("FramePool: needs at least one buffer");
  slots_.reserve(buffers);
  free_.reserve(buffers);
  for (std::size_t i = 0; i < buffers; ++i) {
    auto slot = std::make_unique<FrameRef::Slot>();
    slot->pool = this;
    slot->buffer = bytes_per_buffer > 0 ? memory_.data() + i * bytes_per_buffer : nullptr;
    free_.push_back(slot.get());
    slots_.push_back(std::move(slot));
  }
}

FramePool::~FramePool() = default;

FrameRef FramePool::acquire() {
  FrameRef::Slot* slot = nullptr;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!free_.empty()) {
      slot = free_.back();
      free_.pop_back();
    }
  }
  if (slot == nullptr) {
    exhausted_.fetch_add(1, std::memory_order_relaxed);
    return FrameRef();
  }
  slot->frame = Frame{};
  slot->frame.data = slot->buffer;
  slot->refs.store(1, std::memory_order_relaxed);
  return FrameRef(slot);
}

FrameRef FramePool::copy(const Frame& frame, bool y_plane) {
  const bool luma = y_plane && frame.format == PixelFormat::yuyv;
  const PixelFormat format = luma ? PixelFormat::gray8 : frame.format;
  const auto row = static_cast<std::size_t>(frame.width) * static_cast<std::size_t>(bytes_per_pixel(format));
  if (row * static_cast<std::size_t>(frame.height) > bytes_) {
    throw Error("FramePool::copy: a " + std::to_string(frame.width) + "x" + std::to_string(frame.height) +
                " frame needs " + std::to_string(row * static_cast<std::size_t>(frame.height)) +
                " bytes, the pool's buffers hold " + std::to_string(bytes_));
  }
  FrameRef ref = acquire();
  if (!ref) return ref;
  Frame& h = ref.header();
  std::uint8_t* pixels = ref.mutable_data();
  h = frame;
  h.format = format;
  h.stride = static_cast<int>(row);
  h.data = pixels;
  for (int y = 0; y < frame.height; ++y) {
    const std::uint8_t* src = frame.data + static_cast<std::size_t>(y) * static_cast<std::size_t>(frame.stride);
    std::uint8_t* dst = pixels + static_cast<std::size_t>(y) * row;
    if (luma) {
      for (int x = 0; x < frame.width; ++x) dst[x] = src[2 * x];
    } else {
      std::memcpy(dst, src, row);
    }
  }
  return ref;
}

FrameRef FramePool::lend(const Frame& frame, void (*release)(void*), void* context) {
  FrameRef ref = acquire();
  if (!ref) {
    if (release != nullptr) release(context);
    return ref;
  }
  ref.slot_->frame = frame;
  ref.slot_->release = release;
  ref.slot_->context = context;
  return ref;
}

std::size_t FramePool::in_use() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return slots_.size() - free_.size();
}

void FramePool::give_back(FrameRef::Slot* slot) {
  std::lock_guard<std::mutex> lock(mutex_);
  free_.push_back(slot);  // capacity was reserved for every slot: no allocation
}

}  // namespace hmdtrack

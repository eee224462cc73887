// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Groups frames of the headset cameras into headset frames H_t (paper §5.1), one frame per
/// camera role, matched by timestamp within a tolerance tied to the frame period.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "hmdtrack/types.hpp"

namespace hmdtrack {

/// @brief The part of a frame the synchronizer looks at; `id` is the caller's handle to the frame.
struct SyncItem {
  Timestamp timestamp = 0;
  std::uint64_t id = 0;
};

/// @brief One matched set: a frame for each role.
struct SyncedSet {
  /// The set's time: the mouth camera's timestamp (the reference role).
  Timestamp timestamp = 0;
  std::array<SyncItem, 3> items{};  ///< indexed by CameraRole
  /// items[r].timestamp − timestamp, per role.
  std::array<std::int64_t, 3> skew_ns{};
};

/// @brief What the synchronizer did with every frame it was given.
struct SyncStats {
  std::uint64_t sets = 0;
  std::array<std::uint64_t, 3> pushed{};
  /// Frames with no partner within tolerance (another camera missed that instant).
  std::array<std::uint64_t, 3> unmatched{};
  /// Frames refused because their timestamp was not after the previous one of that camera.
  std::array<std::uint64_t, 3> out_of_order{};
  /// Frames still waiting when the stream was flushed.
  std::array<std::uint64_t, 3> flushed{};
  std::int64_t max_abs_skew_ns = 0;
};

/// @brief Streaming matcher. Frames of each role must arrive in increasing timestamp order per role
/// (roles may interleave arbitrarily). A set is emitted as soon as every role has a frame and the
/// heads of all queues lie within `tolerance_ns` of the latest head; a head older than that can never
/// be matched (every other role has already moved past it) and is dropped as unmatched.
/// Rule from librealsense's syncer and the paper's headset frames: equal within half a frame period.
class Synchronizer {
 public:
  /// @param tolerance_ns  half the frame period is the usual choice (see tolerance_for_rate()).
  /// @param max_queue     frames held per role before the oldest is dropped as unmatched.
  explicit Synchronizer(std::int64_t tolerance_ns, std::size_t max_queue = 16);

  /// Half the frame period of `rate_hz`, in nanoseconds.
  static std::int64_t tolerance_for_rate(double rate_hz);

  /// Offers a frame. Returns false (and counts it) when its timestamp is not after the last one
  /// of the same role; the synchronizer's state is then unchanged.
  bool push(CameraRole role, SyncItem item);
  /// The next complete set, if one can be formed from what was pushed.
  std::optional<SyncedSet> pop();
  /// Declares the end of the stream: whatever is still queued is counted as flushed.
  void flush();

  const SyncStats& stats() const { return stats_; }
  std::int64_t tolerance_ns() const { return tolerance_ns_; }
  /// Frames dropped for any reason, per role.
  std::uint64_t dropped(CameraRole role) const;
  /// The id of the oldest frame of `role` still waiting, if any: every frame of that role pushed
  /// before it has been emitted in a set or dropped (so its owner may let go of it).
  std::optional<std::uint64_t> oldest_waiting(CameraRole role) const;

 private:
  /// A fixed ring of max_queue items: push and pop never allocate (the pipeline's hot path).
  class Ring {
   public:
    explicit Ring(std::size_t capacity) : items_(capacity) {}
    bool empty() const { return size_ == 0; }
    std::size_t size() const { return size_; }
    const SyncItem& front() const { return items_[head_]; }
    void pop_front() { head_ = (head_ + 1) % items_.size(), --size_; }
    void push_back(const SyncItem& item) { items_[(head_ + size_++) % items_.size()] = item; }
    void clear() { head_ = size_ = 0; }

   private:
    std::vector<SyncItem> items_;
    std::size_t head_ = 0;
    std::size_t size_ = 0;
  };

  std::int64_t tolerance_ns_;
  std::size_t max_queue_;
  std::array<Ring, 3> queues_;
  std::array<std::optional<Timestamp>, 3> last_;
  SyncStats stats_;
};

}  // namespace hmdtrack

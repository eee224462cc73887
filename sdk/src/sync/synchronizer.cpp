// SPDX-License-Identifier: Apache-2.0
#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "hmdtrack/error.hpp"
#include "hmdtrack/sync.hpp"

namespace hmdtrack {

Synchronizer::Synchronizer(std::int64_t tolerance_ns, std::size_t max_queue)
    : tolerance_ns_(tolerance_ns), max_queue_(max_queue), queues_{Ring(max_queue), Ring(max_queue), Ring(max_queue)} {
  if (tolerance_ns <= 0) throw Error("Synchronizer: tolerance must be above 0 ns");
  if (max_queue == 0) throw Error("Synchronizer: max_queue must be at least 1");
}

std::int64_t Synchronizer::tolerance_for_rate(double rate_hz) {
  if (!(rate_hz > 0)) throw Error("Synchronizer: frame rate must be above 0 Hz");
  return static_cast<std::int64_t>(std::llround(0.5e9 / rate_hz));
}

bool Synchronizer::push(CameraRole role, SyncItem item) {
  const auto r = static_cast<std::size_t>(role);
  if (last_[r] && item.timestamp <= *last_[r]) {
    ++stats_.out_of_order[r];
    return false;
  }
  last_[r] = item.timestamp;
  ++stats_.pushed[r];
  auto& q = queues_[r];
  if (q.size() == max_queue_) {
    // Bounded: one camera running far ahead of a stalled one must not grow memory.
    q.pop_front();
    ++stats_.unmatched[r];
  }
  q.push_back(item);
  return true;
}

std::optional<SyncedSet> Synchronizer::pop() {
  while (true) {
    Timestamp newest = 0;
    for (const auto& q : queues_) {
      if (q.empty()) return std::nullopt;
      newest = std::max(newest, q.front().timestamp);
    }
    // A head older than newest - tolerance can never be matched: the role that holds `newest`
    // has nothing earlier left, so drop it and look again.
    bool dropped = false;
    for (std::size_t r = 0; r < queues_.size(); ++r) {
      if (queues_[r].front().timestamp < newest - tolerance_ns_) {
        queues_[r].pop_front();
        ++stats_.unmatched[r];
        dropped = true;
      }
    }
    if (dropped) continue;

    SyncedSet set;
    set.timestamp = queues_[static_cast<std::size_t>(CameraRole::mouth)].front().timestamp;
    for (std::size_t r = 0; r < queues_.size(); ++r) {
      set.items[r] = queues_[r].front();
      queues_[r].pop_front();
      set.skew_ns[r] = set.items[r].timestamp - set.timestamp;
      stats_.max_abs_skew_ns = std::max(stats_.max_abs_skew_ns, std::abs(set.skew_ns[r]));
    }
    ++stats_.sets;
    return set;
  }
}

void Synchronizer::flush() {
  for (std::size_t r = 0; r < queues_.size(); ++r) {
    stats_.flushed[r] += queues_[r].size();
    queues_[r].clear();
  }
}

std::uint64_t Synchronizer::dropped(CameraRole role) const {
  const auto r = static_cast<std::size_t>(role);
  return stats_.unmatched[r] + stats_.out_of_order[r] + stats_.flushed[r];
}

std::optional<std::uint64_t> Synchronizer::oldest_waiting(CameraRole role) const {
  const auto& q = queues_[static_cast<std::size_t>(role)];
  if (q.empty()) return std::nullopt;
  return q.front().id;
}

}  // namespace hmdtrack

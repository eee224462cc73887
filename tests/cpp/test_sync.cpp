// SPDX-License-Identifier: Apache-2.0
// Scripted timestamps in, exact frame groups out (librealsense's syncer tests do the same).
#include <gtest/gtest.h>

#include <vector>

#include "hmdtrack/sync.hpp"

using namespace hmdtrack;

namespace {

constexpr std::int64_t kPeriod = 11'111'111;  // 90 Hz
const std::int64_t kTol = Synchronizer::tolerance_for_rate(90.0);

struct Push {
  CameraRole role;
  Timestamp t;
};

// Pushes in the given order, popping after every push; returns the sets' (mouth, left, right) ids.
std::vector<std::array<std::uint64_t, 3>> run(Synchronizer& s, const std::vector<Push>& pushes) {
  std::vector<std::array<std::uint64_t, 3>> sets;
  std::uint64_t id = 0;
  for (const Push& p : pushes) {
    s.push(p.role, {p.t, id++});
    while (auto set = s.pop()) sets.push_back({set->items[0].id, set->items[1].id, set->items[2].id});
  }
  return sets;
}

std::vector<Push> regular(int frames, std::int64_t jitter_ns = 0) {
  std::vector<Push> pushes;
  for (int i = 0; i < frames; ++i) {
    for (CameraRole role : kHeadsetRoles) {
      // Deterministic jitter pattern, different per role: −j, 0, +j.
      const std::int64_t j = (static_cast<int>(role) - 1) * jitter_ns * ((i % 2) ? 1 : -1);
      pushes.push_back({role, i * kPeriod + j});
    }
  }
  return pushes;
}

}  // namespace

TEST(Sync, ToleranceIsHalfThePeriod) { EXPECT_EQ(kTol, 5'555'556); }

TEST(Sync, PerfectlyAlignedStreamsGiveOneSetPerInstant) {
  Synchronizer s(kTol);
  auto sets = run(s, regular(5));
  ASSERT_EQ(sets.size(), 5u);
  for (std::uint64_t i = 0; i < 5; ++i) EXPECT_EQ(sets[i], (std::array<std::uint64_t, 3>{3 * i, 3 * i + 1, 3 * i + 2}));
  EXPECT_EQ(s.stats().max_abs_skew_ns, 0);
}

TEST(Sync, JitterWithinToleranceStillMatches) {
  Synchronizer s(kTol);
  auto sets = run(s, regular(6, 2'000'000));  // mouth −2 ms, eye_right +2 ms: 4 ms apart, tolerance 5.56 ms
  EXPECT_EQ(sets.size(), 6u);
  EXPECT_EQ(s.stats().max_abs_skew_ns, 4'000'000);
  EXPECT_EQ(s.stats().unmatched, (std::array<std::uint64_t, 3>{0, 0, 0}));
}

TEST(Sync, SkewIsRelativeToMouth) {
  Synchronizer s(kTol);
  s.push(CameraRole::eye_left, {1000, 1});
  s.push(CameraRole::mouth, {1500, 0});
  s.push(CameraRole::eye_right, {2100, 2});
  auto set = s.pop();
  ASSERT_TRUE(set);
  EXPECT_EQ(set->timestamp, 1500);
  EXPECT_EQ(set->skew_ns, (std::array<std::int64_t, 3>{0, -500, 600}));
}

TEST(Sync, MissingFrameDropsOnlyItsPartners) {
  auto pushes = regular(5);
  // Remove eye_right's frame at instant 2.
  pushes.erase(pushes.begin() + 2 * 3 + 2);
  Synchronizer s(kTol);
  auto sets = run(s, pushes);
  ASSERT_EQ(sets.size(), 4u);
  EXPECT_EQ(sets[2][0], 8u);  // instant 3's mouth frame: the 9th push now that one was removed
  EXPECT_EQ(s.stats().unmatched, (std::array<std::uint64_t, 3>{1, 1, 0}));
  EXPECT_EQ(s.dropped(CameraRole::mouth), 1u);
}

TEST(Sync, ReorderedArrivalAcrossRolesIsFine) {
  // All of eye_right first, then mouth, then eye_left: per-role order is all that matters.
  std::vector<Push> pushes;
  for (CameraRole role : {CameraRole::eye_right, CameraRole::mouth, CameraRole::eye_left}) {
    for (int i = 0; i < 4; ++i) pushes.push_back({role, i * kPeriod + 100 * static_cast<int>(role)});
  }
  Synchronizer s(kTol);
  EXPECT_EQ(run(s, pushes).size(), 4u);
}

TEST(Sync, TimestampGoingBackwardsIsRejectedWithoutCorruptingState) {
  Synchronizer s(kTol);
  ASSERT_TRUE(s.push(CameraRole::mouth, {2 * kPeriod, 0}));
  EXPECT_FALSE(s.push(CameraRole::mouth, {kPeriod, 1}));      // backwards
  EXPECT_FALSE(s.push(CameraRole::mouth, {2 * kPeriod, 2}));  // duplicate
  EXPECT_EQ(s.stats().out_of_order[0], 2u);
  s.push(CameraRole::eye_left, {2 * kPeriod + 10, 3});
  s.push(CameraRole::eye_right, {2 * kPeriod - 10, 4});
  auto set = s.pop();
  ASSERT_TRUE(set);
  EXPECT_EQ(set->items[0].id, 0u);  // the accepted frame, not the rejected ones
  EXPECT_FALSE(s.pop());
}

TEST(Sync, OneCameraDeadGivesNoSetsAndBoundedQueues) {
  Synchronizer s(kTol, 4);
  std::vector<Push> pushes;
  for (int i = 0; i < 20; ++i) {
    pushes.push_back({CameraRole::mouth, i * kPeriod});
    pushes.push_back({CameraRole::eye_left, i * kPeriod});
  }
  EXPECT_TRUE(run(s, pushes).empty());
  // Every frame beyond the queue bound was dropped and counted; the rest are flushed at the end.
  EXPECT_EQ(s.stats().unmatched[0], 16u);
  EXPECT_EQ(s.stats().unmatched[1], 16u);
  s.flush();
  EXPECT_EQ(s.stats().flushed[0], 4u);
  EXPECT_EQ(s.dropped(CameraRole::eye_left), 20u);
}

TEST(Sync, PhaseOffsetBeyondHalfAPeriodPairsWithTheNeighbouringFrame) {
  // A camera 0.6 periods late is 0.4 periods early for the next instant: the nearer frame wins.
  Synchronizer s(kTol);
  std::vector<Push> pushes;
  const std::int64_t offset = kPeriod * 6 / 10;
  for (int i = 0; i < 6; ++i) {
    pushes.push_back({CameraRole::mouth, i * kPeriod});
    pushes.push_back({CameraRole::eye_left, i * kPeriod});
    pushes.push_back({CameraRole::eye_right, i * kPeriod + offset});
  }
  std::vector<SyncedSet> sets;
  std::uint64_t id = 0;
  for (const Push& p : pushes) {
    s.push(p.role, {p.t, id++});
    while (auto set = s.pop()) sets.push_back(*set);
  }
  ASSERT_EQ(sets.size(), 5u);
  EXPECT_EQ(sets[0].timestamp, kPeriod);
  EXPECT_EQ(sets[0].skew_ns[2], offset - kPeriod);
  EXPECT_EQ(s.stats().unmatched, (std::array<std::uint64_t, 3>{1, 1, 0}));
}

TEST(Sync, OffsetJustInsideToleranceMatches) {
  Synchronizer s(kTol);
  std::vector<Push> pushes;
  for (int i = 0; i < 6; ++i) {
    pushes.push_back({CameraRole::mouth, i * kPeriod});
    pushes.push_back({CameraRole::eye_left, i * kPeriod});
    pushes.push_back({CameraRole::eye_right, i * kPeriod + kTol});
  }
  EXPECT_EQ(run(s, pushes).size(), 6u);
}

TEST(Sync, BadConfiguration) {
  EXPECT_ANY_THROW(Synchronizer(0));
  EXPECT_ANY_THROW(Synchronizer::tolerance_for_rate(0.0));
}

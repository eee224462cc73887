// SPDX-License-Identifier: Apache-2.0
// The whole replay path in C++ (and so under the sanitizers): bundled recording + bundled model.
// Values are checked against an independent Python pipeline in tests/python/test_pipeline.py.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "hmdtrack/error.hpp"
#include "hmdtrack/tracker.hpp"

namespace fs = std::filesystem;
using namespace hmdtrack;

namespace {

const fs::path kRecording = fs::path(HMDTRACK_SOURCE_DIR) / "tests" / "fixtures" / "sim-real";
const fs::path kModel = fs::path(HMDTRACK_SOURCE_DIR) / "models" / "default";

std::vector<TrackResult> run_all(const TrackerOptions& options = {}) {
  Tracker tracker(kRecording, kModel, options);
  std::vector<TrackResult> results;
  TrackResult r;
  while (tracker.next(r)) results.push_back(r);
  return results;
}

}  // namespace

TEST(Tracker, ReplaysTheBundledRecording) {
  Tracker tracker(kRecording, kModel);
  TrackResult r;
  std::vector<Timestamp> times;
  while (tracker.next(r)) {
    times.push_back(r.timestamp);
    ASSERT_EQ(r.z.size(), 256u);
    ASSERT_EQ(r.y.size(), 256u);
    for (float v : r.z) ASSERT_TRUE(std::isfinite(v));
    EXPECT_EQ(r.frame_timestamps[0], r.timestamp);
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(r.skew_ns[k], r.frame_timestamps[k] - r.timestamp);
      EXPECT_LE(std::abs(r.skew_ns[k]), Synchronizer::tolerance_for_rate(90.0));
    }
  }
  EXPECT_EQ(times.size(), 52u);  // 60 instants, 16 frames dropped by the simulated cameras
  EXPECT_TRUE(std::is_sorted(times.begin(), times.end()));
  const TrackerStats& s = tracker.stats();
  EXPECT_EQ(s.results, 52u);
  EXPECT_EQ(s.frames_in, 172u);
  EXPECT_EQ(s.sync.unmatched, (std::array<std::uint64_t, 3>{5, 5, 6}));
  EXPECT_TRUE(tracker.manifest().trained);  // the bundled default model
  EXPECT_FALSE(tracker.next(r));  // stays at the end
}

TEST(Tracker, DeterministicAcrossRunsAndThreadCounts) {
  const auto a = run_all();
  TrackerOptions one_thread;
  one_thread.encoder.intra_op_threads = 1;
  const auto b = run_all(one_thread);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].timestamp, b[i].timestamp);
    for (std::size_t k = 0; k < a[i].z.size(); ++k) ASSERT_NEAR(a[i].z[k], b[i].z[k], 1e-5f);
  }
}

TEST(Tracker, MissingRecordingOrModel) {
  EXPECT_THROW(Tracker(kRecording / "nope", kModel), Error);
  EXPECT_THROW(Tracker(kRecording, kModel / "nope"), Error);
}

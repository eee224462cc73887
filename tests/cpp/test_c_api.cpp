// SPDX-License-Identifier: Apache-2.0
// The C ABI (libhmdtrack_c.so) against the C++ API it wraps: the same z from a replay, from pushed frames and
// from a replayed live tracker; statuses and messages for every kind of bad call, none of which loses a result.
// This binary links the C++ library too, for the reference: the shared library's own copy of it is hidden
// behind its version script, so the two do not meet.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstddef>
#include <cstring>
#include <filesystem>
#include <future>
#include <limits>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hmdtrack/hmdtrack.h"
#include "hmdtrack/image.hpp"
#include "hmdtrack/recording.hpp"
#include "hmdtrack/tracker.hpp"
#include "hmdtrack/version.hpp"

namespace fs = std::filesystem;

namespace {

const fs::path kRecording = fs::path(HMDTRACK_SOURCE_DIR) / "tests" / "fixtures" / "sim-real";
const fs::path kModel = fs::path(HMDTRACK_SOURCE_DIR) / "models" / "default";

std::vector<hmdtrack::TrackResult> reference() {
  hmdtrack::TrackerOptions options;
  options.encoder.intra_op_threads = 1;
  hmdtrack::Tracker tracker(kRecording, kModel, options);
  std::vector<hmdtrack::TrackResult> out;
  hmdtrack::TrackResult r;
  while (tracker.next(r)) out.push_back(r);
  return out;
}

const std::vector<hmdtrack::TrackResult>& expected() {
  static const std::vector<hmdtrack::TrackResult> results = reference();
  return results;
}

hmdtrack_options one_thread(bool lossless = true) {
  hmdtrack_options o;
  hmdtrack_options_init(&o, sizeof o);
  o.intra_op_threads = 1;
  o.lossless = lossless ? 1 : 0;
  return o;
}

/// A result with buffers of its own.
struct Buffers {
  std::vector<float> z = std::vector<float>(256), y = std::vector<float>(256), log_sigma = std::vector<float>(256);
  hmdtrack_result r{};
  Buffers() {
    r.struct_size = sizeof r;
    r.z = z.data();
    r.z_capacity = static_cast<uint32_t>(z.size());
    r.y = y.data();
    r.y_capacity = static_cast<uint32_t>(y.size());
    r.log_sigma = log_sigma.data();
    r.log_sigma_capacity = static_cast<uint32_t>(log_sigma.size());
  }
};

/// The codes of `r` equal the reference's k-th result's within `tolerance`.
void expect_codes(const hmdtrack_result& r, std::size_t k, float tolerance) {
  const hmdtrack::TrackResult& want = expected().at(k);
  ASSERT_EQ(r.z_dim, want.z.size());
  ASSERT_EQ(r.y_dim, want.y.size());
  EXPECT_EQ(r.timestamp_ns, want.timestamp) << k;
  EXPECT_EQ(r.neutral_hold != 0, want.neutral_hold) << k;
  for (std::size_t i = 0; i < want.z.size(); ++i) ASSERT_NEAR(r.z[i], want.z[i], tolerance) << k << " z " << i;
  for (std::size_t i = 0; i < want.y.size(); ++i) {  // the optional buffers, where given
    if (r.y != nullptr) ASSERT_NEAR(r.y[i], want.y[i], tolerance) << k << " y " << i;
    if (r.log_sigma != nullptr) ASSERT_NEAR(r.log_sigma[i], want.log_sigma[i], tolerance) << k << " log_sigma " << i;
  }
  for (int role = 0; role < 3; ++role) {
    EXPECT_EQ(r.frame_timestamp_ns[role], want.frame_timestamps[static_cast<std::size_t>(role)]);
    EXPECT_EQ(r.skew_ns[role], want.skew_ns[static_cast<std::size_t>(role)]);
  }
}

std::string last_error() { return hmdtrack_last_error(); }

/// Every headset frame of the bundled recording, in timestamp order across the cameras (as replay delivers).
struct Pushed {
  int32_t role;  // an hmdtrack_role
  int64_t timestamp;
  hmdtrack::Image image;
};

std::vector<Pushed> recording_frames(std::array<hmdtrack_camera, 3>& cameras) {
  hmdtrack::RecordingReader rec(kRecording);
  std::vector<Pushed> out;
  for (hmdtrack::CameraRole role : hmdtrack::kHeadsetRoles) {
    const std::size_t cam = rec.camera_for_role(role);
    const auto& c = rec.cameras()[cam];
    const int32_t r = static_cast<int32_t>(role);
    cameras[static_cast<std::size_t>(role)] = {r, c.width, c.height, HMDTRACK_FORMAT_GRAY8, c.rate_hz};
    for (std::size_t k = 0; k < rec.frames(cam).size(); ++k) {
      Pushed p{r, rec.frames(cam)[k].timestamp, {}};
      rec.read_image(cam, k, p.image);
      out.push_back(std::move(p));
    }
  }
  std::stable_sort(out.begin(), out.end(), [](const Pushed& a, const Pushed& b) { return a.timestamp < b.timestamp; });
  return out;
}

}  // namespace

TEST(CApi, VersionsAndStatusNames) {
  EXPECT_EQ(hmdtrack_abi_version(), static_cast<uint32_t>(HMDTRACK_ABI_VERSION));
  EXPECT_EQ(hmdtrack_version(), hmdtrack::version());
  EXPECT_STREQ(hmdtrack_status_name(HMDTRACK_END), "HMDTRACK_END");
  EXPECT_STREQ(hmdtrack_status_name(HMDTRACK_ERROR_BUFFER_TOO_SMALL), "HMDTRACK_ERROR_BUFFER_TOO_SMALL");
  EXPECT_STREQ(hmdtrack_status_name(static_cast<hmdtrack_status>(77)), "unknown status");  // within its 32 bits
  static_assert(sizeof(hmdtrack_status) == 4);  // returned by value: 32 bits, whatever the compiler
}

TEST(CApi, OptionsInitWritesOnlyWhatTheCallersStructHolds) {
  // A caller built against an older, shorter struct: the library must not write past its size.
  std::array<unsigned char, sizeof(hmdtrack_options) + 16> bytes;
  bytes.fill(0xAB);
  const std::size_t older = offsetof(hmdtrack_options, calibration);
  hmdtrack_options_init(reinterpret_cast<hmdtrack_options*>(bytes.data()), older);
  for (std::size_t i = older; i < bytes.size(); ++i) ASSERT_EQ(bytes[i], 0xAB) << i;
  hmdtrack_options covered;  // what it did write: the fields the size covers, with their defaults
  std::memcpy(&covered, bytes.data(), older);
  EXPECT_EQ(covered.struct_size, older);
  EXPECT_EQ(covered.int8, 0);
  EXPECT_EQ(covered.intra_op_threads, 0);
  // And a caller whose struct is too short for struct_size itself is left alone.
  bytes.fill(0xAB);
  hmdtrack_options_init(reinterpret_cast<hmdtrack_options*>(bytes.data()), 4);
  EXPECT_EQ(bytes[0], 0xAB);
  hmdtrack_options o;
  hmdtrack_options_init(&o, sizeof o);
  EXPECT_EQ(o.struct_size, sizeof o);
  EXPECT_EQ(o.int8, 0);
  EXPECT_EQ(o.calibration, nullptr);
  EXPECT_FLOAT_EQ(o.min_confidence, 0.05f);
  EXPECT_EQ(o.inference_cpu, HMDTRACK_AUTO_CPU);
  EXPECT_EQ(o.lossless, 0);
  EXPECT_EQ(o.reserved0, 0);
}

TEST(CApi, ReplayGivesTheCppTrackersResults) {
  const hmdtrack_options o = one_thread();
  hmdtrack_replay* replay = nullptr;
  ASSERT_EQ(hmdtrack_replay_open(kRecording.c_str(), kModel.c_str(), &o, &replay), HMDTRACK_OK) << last_error();
  EXPECT_EQ(hmdtrack_replay_z_dim(replay), 256u);
  EXPECT_EQ(hmdtrack_replay_y_dim(replay), 256u);
  Buffers b;
  std::size_t k = 0;
  hmdtrack_status s;
  while ((s = hmdtrack_replay_next(replay, &b.r)) == HMDTRACK_OK) {
    expect_codes(b.r, k, 0.0f);  // the same code on the same ONNX Runtime, one thread: bit for bit
    EXPECT_EQ(b.r.sequence, k);
    EXPECT_EQ(b.r.latency_ns, 0);
    EXPECT_GT(b.r.confidence, 0.0f);
    EXPECT_LE(b.r.confidence, 1.0f);
    EXPECT_EQ(b.r.is_valid, 1);
    ++k;
  }
  EXPECT_EQ(s, HMDTRACK_END);
  EXPECT_EQ(k, expected().size());
  EXPECT_GT(k, 40u);
  EXPECT_EQ(hmdtrack_replay_next(replay, &b.r), HMDTRACK_END);  // and stays at the end
  hmdtrack_replay_close(replay);
  hmdtrack_replay_close(nullptr);
}

TEST(CApi, AResultBufferTooSmallIsRefusedAndLosesNoResult) {
  hmdtrack_replay* replay = nullptr;
  const hmdtrack_options o = one_thread();
  ASSERT_EQ(hmdtrack_replay_open(kRecording.c_str(), kModel.c_str(), &o, &replay), HMDTRACK_OK) << last_error();
  Buffers b;
  b.r.z_capacity = 255;
  EXPECT_EQ(hmdtrack_replay_next(replay, &b.r), HMDTRACK_ERROR_BUFFER_TOO_SMALL);
  EXPECT_EQ(last_error(), "hmdtrack_replay_next: result.z_capacity is 255, the model's code has 256");
  b.r.z_capacity = 256;
  b.r.log_sigma_capacity = 10;
  EXPECT_EQ(hmdtrack_replay_next(replay, &b.r), HMDTRACK_ERROR_BUFFER_TOO_SMALL);
  b.r.log_sigma = nullptr;  // optional: not written
  b.r.struct_size = 8;
  EXPECT_EQ(hmdtrack_replay_next(replay, &b.r), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_NE(last_error().find("hmdtrack_result.struct_size is 8, expected at least"), std::string::npos) << last_error();
  b.r.struct_size = sizeof b.r;
  b.r.z = nullptr;
  EXPECT_EQ(hmdtrack_replay_next(replay, &b.r), HMDTRACK_ERROR_INVALID_ARGUMENT);
  b.r.z = b.z.data();
  ASSERT_EQ(hmdtrack_replay_next(replay, &b.r), HMDTRACK_OK);
  expect_codes(b.r, 0, 0.0f);  // the first headset frame's: none was taken by the refused calls (log_sigma unasked)
  EXPECT_EQ(b.r.log_sigma, nullptr);
  hmdtrack_replay_close(replay);
}

TEST(CApi, BadArgumentsAndFilesGetAStatusAndAMessage) {
  hmdtrack_replay* replay = reinterpret_cast<hmdtrack_replay*>(0x1);
  EXPECT_EQ(hmdtrack_replay_open(kRecording.c_str(), "/nonexistent/model", nullptr, &replay), HMDTRACK_ERROR);
  EXPECT_EQ(replay, nullptr);  // *out is cleared on failure
  EXPECT_NE(last_error().find("hmdtrack_replay_open: "), std::string::npos) << last_error();
  EXPECT_NE(last_error().find("/nonexistent/model"), std::string::npos) << last_error();
  EXPECT_EQ(hmdtrack_replay_open(nullptr, kModel.c_str(), nullptr, &replay), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(last_error(), "hmdtrack_replay_open: recording is NULL");
  EXPECT_EQ(hmdtrack_replay_open(kRecording.c_str(), kModel.c_str(), nullptr, nullptr), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(hmdtrack_replay_next(nullptr, nullptr), HMDTRACK_ERROR_INVALID_ARGUMENT);

  hmdtrack_options o = one_thread();
  o.struct_size = 4;
  EXPECT_EQ(hmdtrack_replay_open(kRecording.c_str(), kModel.c_str(), &o, &replay), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_NE(last_error().find("hmdtrack_options.struct_size is 4"), std::string::npos) << last_error();
  o = one_thread();
  o.min_confidence = 2.0f;
  EXPECT_EQ(hmdtrack_replay_open(kRecording.c_str(), kModel.c_str(), &o, &replay), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_NE(last_error().find("min_confidence is 2"), std::string::npos) << last_error();
  o = one_thread();
  o.calibration = "/nonexistent/headset.yaml";
  EXPECT_EQ(hmdtrack_replay_open(kRecording.c_str(), kModel.c_str(), &o, &replay), HMDTRACK_ERROR);
  EXPECT_EQ(last_error().rfind("hmdtrack_replay_open: hmdtrack_options.calibration: /nonexistent/headset.yaml", 0), 0u)
      << last_error();
  o = one_thread();
  o.int8 = 1;  // the default package has one: accepted
  ASSERT_EQ(hmdtrack_replay_open(kRecording.c_str(), kModel.c_str(), &o, &replay), HMDTRACK_OK) << last_error();
  hmdtrack_replay_close(replay);

  // Messages are per thread: another thread's failure leaves this one's.
  EXPECT_EQ(hmdtrack_replay_open(nullptr, kModel.c_str(), nullptr, &replay), HMDTRACK_ERROR_INVALID_ARGUMENT);
  std::string other;
  std::thread([&] {
    EXPECT_STREQ(hmdtrack_last_error(), "");
    hmdtrack_replay_next(nullptr, nullptr);
    other = hmdtrack_last_error();
  }).join();
  EXPECT_EQ(other, "hmdtrack_replay_next: replay is NULL");
  EXPECT_EQ(last_error(), "hmdtrack_replay_open: recording is NULL");
}

TEST(CApi, EveryResultBelowMinConfidenceIsInvalid) {
  hmdtrack_options o = one_thread();
  o.min_confidence = 1.0f;  // exp(−mean σ²) < 1 for any σ > 0
  hmdtrack_replay* replay = nullptr;
  ASSERT_EQ(hmdtrack_replay_open(kRecording.c_str(), kModel.c_str(), &o, &replay), HMDTRACK_OK) << last_error();
  Buffers b;
  int n = 0;
  while (hmdtrack_replay_next(replay, &b.r) == HMDTRACK_OK) {
    EXPECT_EQ(b.r.is_valid, 0);
    ++n;
  }
  EXPECT_EQ(static_cast<std::size_t>(n), expected().size());
  hmdtrack_replay_close(replay);
}

namespace {
struct Callbacks {
  std::mutex mutex;
  std::vector<std::vector<float>> z;
  std::vector<uint64_t> sequence;
};
void on_result(const hmdtrack_result* r, void* user) {
  auto* c = static_cast<Callbacks*>(user);
  std::lock_guard<std::mutex> lock(c->mutex);
  c->z.emplace_back(r->z, r->z + r->z_dim);
  c->sequence.push_back(r->sequence);
}
void count_release(void* n) { ++*static_cast<std::atomic<int>*>(n); }
}  // namespace

TEST(CApi, PushedFramesGiveTheReplaysResultsAndTheStreamEnds) {
  std::array<hmdtrack_camera, 3> cameras{};
  const std::vector<Pushed> frames = recording_frames(cameras);
  const hmdtrack_options o = one_thread();
  hmdtrack_live* live = nullptr;
  ASSERT_EQ(hmdtrack_live_create_push(cameras.data(), 3, kModel.c_str(), &o, &live), HMDTRACK_OK) << last_error();
  EXPECT_EQ(hmdtrack_live_z_dim(live), 256u);
  EXPECT_EQ(hmdtrack_live_y_dim(live), 256u);
  EXPECT_EQ(hmdtrack_live_has_session_reference(live), 1);  // the default centres its eyes on the hold
  EXPECT_EQ(hmdtrack_live_has_session_reference(nullptr), 0);
  Callbacks callbacks;
  ASSERT_EQ(hmdtrack_live_on_result(live, on_result, &callbacks), HMDTRACK_OK);
  // The recording's hold, as the replay marks it: from the first headset frame to its neutral_hold_end_ns.
  const auto hold_end = hmdtrack::neutral_hold_end(hmdtrack::RecordingReader(kRecording));
  ASSERT_TRUE(hold_end.has_value());
  ASSERT_EQ(hmdtrack_live_hold_neutral_for(live, *hold_end - expected()[0].timestamp), HMDTRACK_OK);
  Buffers latest;
  EXPECT_EQ(hmdtrack_live_latest(live, &latest.r), HMDTRACK_NONE_YET);
  ASSERT_EQ(hmdtrack_live_start(live), HMDTRACK_OK) << last_error();
  EXPECT_EQ(hmdtrack_live_on_result(live, on_result, &callbacks), HMDTRACK_ERROR_STATE);
  EXPECT_EQ(hmdtrack_live_start(live), HMDTRACK_ERROR_STATE);

  std::atomic<int> released{0};
  std::thread pusher([&] {  // the camera side, on a thread of its own; the caller below polls
    for (std::size_t k = 0; k < frames.size(); ++k) {
      const Pushed& f = frames[k];
      const int32_t stride = static_cast<int32_t>(f.image.stride());
      const hmdtrack_status s = k % 2 == 0 ? hmdtrack_live_push(live, f.role, f.image.data(), f.image.size_bytes(), stride, f.timestamp, 0)
                                           : hmdtrack_live_push_lent(live, f.role, f.image.data(), f.image.size_bytes(), stride, f.timestamp, 0,
                                                                     count_release, &released);
      ASSERT_EQ(s, HMDTRACK_OK) << k << " " << last_error();
    }
    ASSERT_EQ(hmdtrack_live_end_of_stream(live), HMDTRACK_OK);
  });
  Buffers b;
  std::size_t k = 0;
  hmdtrack_status s;
  while ((s = hmdtrack_live_next(live, &b.r, 10'000'000'000)) == HMDTRACK_OK) {
    // The live pipeline runs the same encoder on the same tensors (two slots instead of one): 1e-6.
    expect_codes(b.r, k, 1e-6f);
    EXPECT_EQ(b.r.sequence, k);
    EXPECT_GE(b.r.latency_ns, 0);
    ++k;
  }
  pusher.join();
  EXPECT_EQ(s, HMDTRACK_END) << last_error();
  EXPECT_EQ(k, expected().size());
  EXPECT_EQ(hmdtrack_live_finished(live), 1);
  EXPECT_EQ(hmdtrack_live_next(live, &b.r, 0), HMDTRACK_END);
  ASSERT_EQ(hmdtrack_live_latest(live, &latest.r), HMDTRACK_OK);
  EXPECT_EQ(latest.r.sequence, k - 1);

  hmdtrack_live_stats stats{};
  stats.struct_size = sizeof stats;
  ASSERT_EQ(hmdtrack_live_stats_get(live, &stats), HMDTRACK_OK);
  EXPECT_EQ(stats.frames_in, frames.size());
  EXPECT_EQ(stats.delivered, frames.size());
  EXPECT_EQ(stats.results, k);
  EXPECT_EQ(stats.capture_dropped, 0u);
  EXPECT_GT(stats.encode_ns, 0u);
  {
    std::lock_guard<std::mutex> lock(callbacks.mutex);
    ASSERT_EQ(callbacks.z.size(), k);
    for (std::size_t i = 0; i < k; ++i) {
      EXPECT_EQ(callbacks.sequence[i], i);
      for (std::size_t d = 0; d < 256; ++d) ASSERT_NEAR(callbacks.z[i][d], expected()[i].z[d], 1e-6f) << i << " " << d;
    }
  }
  // After the end: pushes are not delivered, and a lent frame is handed back at once.
  const Pushed& f = frames[0];
  const int stride = static_cast<int>(f.image.stride());
  EXPECT_EQ(hmdtrack_live_push(live, f.role, f.image.data(), f.image.size_bytes(), stride, f.timestamp, 0), HMDTRACK_NOT_DELIVERED);
  const int before = released.load();
  EXPECT_EQ(hmdtrack_live_push_lent(live, f.role, f.image.data(), f.image.size_bytes(), stride, f.timestamp, 0, count_release, &released),
            HMDTRACK_NOT_DELIVERED);
  EXPECT_EQ(released.load(), before + 1);
  EXPECT_EQ(hmdtrack_live_stop(live), HMDTRACK_OK);
  hmdtrack_live_destroy(live);
  EXPECT_EQ(released.load(), static_cast<int>(frames.size() / 2) + 1);  // every lent frame handed back
}

TEST(CApi, BadPushesAndCallsOfTheWrongStateAreRefused) {
  std::array<hmdtrack_camera, 3> cameras{};
  const std::vector<Pushed> frames = recording_frames(cameras);
  const hmdtrack_options o = one_thread();
  hmdtrack_live* live = nullptr;
  EXPECT_EQ(hmdtrack_live_create_push(cameras.data(), 2, kModel.c_str(), &o, &live), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(last_error(), "hmdtrack_live_create_push: count is 2, expected the 3 headset cameras");
  std::array<hmdtrack_camera, 3> twice = cameras;
  twice[2].role = HMDTRACK_ROLE_EYE_LEFT;
  EXPECT_EQ(hmdtrack_live_create_push(twice.data(), 3, kModel.c_str(), &o, &live), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(last_error(), "hmdtrack_live_create_push: cameras[2]: role 'eye_left' twice");
  std::array<hmdtrack_camera, 3> odd = cameras;
  odd[1].format = 9;
  EXPECT_EQ(hmdtrack_live_create_push(odd.data(), 3, kModel.c_str(), &o, &live), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(last_error(), "hmdtrack_live_create_push: cameras[1].format is 9, not a pixel format (0 gray8, 1 gray16, "
                         "2 yuyv)");
  odd = cameras;
  odd[1].role = 7;
  EXPECT_EQ(hmdtrack_live_create_push(odd.data(), 3, kModel.c_str(), &o, &live), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(last_error(), "hmdtrack_live_create_push: cameras[1].role is 7, not a headset camera (0 mouth, 1 eye_left, "
                         "2 eye_right)");
  odd = cameras;
  odd[0].width = 0;
  EXPECT_EQ(hmdtrack_live_create_push(odd.data(), 3, kModel.c_str(), &o, &live), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(live, nullptr);

  ASSERT_EQ(hmdtrack_live_create_push(cameras.data(), 3, kModel.c_str(), &o, &live), HMDTRACK_OK) << last_error();
  const Pushed& f = frames[0];
  const int stride = static_cast<int>(f.image.stride());
  // Not started yet: not delivered, nothing else happens.
  EXPECT_EQ(hmdtrack_live_push(live, f.role, f.image.data(), f.image.size_bytes(), stride, f.timestamp, 0), HMDTRACK_NOT_DELIVERED);
  ASSERT_EQ(hmdtrack_live_start(live), HMDTRACK_OK);
  std::atomic<int> released{0};
  EXPECT_EQ(hmdtrack_live_push(live, 3, f.image.data(), f.image.size_bytes(), stride, f.timestamp, 0),
            HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_NE(last_error().find("role is 3, not a headset camera"), std::string::npos) << last_error();
  EXPECT_EQ(hmdtrack_live_push_lent(live, -1, f.image.data(), f.image.size_bytes(), stride, f.timestamp, 0,
                                    count_release, &released),
            HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(released.load(), 1);  // a refused lent frame is handed back
  EXPECT_EQ(hmdtrack_live_push(live, f.role, f.image.data(), f.image.size_bytes(), 3, f.timestamp, 0), HMDTRACK_ERROR);
  EXPECT_NE(last_error().find("stride 3 is less than a row of"), std::string::npos) << last_error();
  EXPECT_EQ(hmdtrack_live_push_lent(live, f.role, f.image.data(), f.image.size_bytes(), 3, f.timestamp, 0, count_release, &released),
            HMDTRACK_ERROR);
  EXPECT_EQ(released.load(), 2);
  EXPECT_EQ(hmdtrack_live_push(live, f.role, nullptr, 0, stride, f.timestamp, 0), HMDTRACK_ERROR_INVALID_ARGUMENT);
  const std::size_t short_by_one = f.image.size_bytes() - 1;  // the last row one byte short
  EXPECT_EQ(hmdtrack_live_push(live, f.role, f.image.data(), short_by_one, stride, f.timestamp, 0), HMDTRACK_ERROR);
  EXPECT_NE(last_error().find(std::to_string(short_by_one) + " bytes, a "), std::string::npos) << last_error();
  EXPECT_NE(last_error().find("needs " + std::to_string(f.image.size_bytes())), std::string::npos) << last_error();
  EXPECT_EQ(hmdtrack_live_push_lent(live, f.role, f.image.data(), short_by_one, stride, f.timestamp, 0, count_release,
                                    &released),
            HMDTRACK_ERROR);
  EXPECT_EQ(released.load(), 3);
  EXPECT_EQ(hmdtrack_live_hold_neutral_for(live, 0), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(last_error(), "hmdtrack_live_hold_neutral_for: duration_ns is 0, expected > 0");
  Buffers b;
  EXPECT_EQ(hmdtrack_live_next(live, &b.r, -1), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(hmdtrack_live_next(live, &b.r, 1'000'000), HMDTRACK_TIMEOUT);  // nothing pushed: no result
  EXPECT_EQ(hmdtrack_live_finished(live), 0);
  hmdtrack_live_stats stats{};
  EXPECT_EQ(hmdtrack_live_stats_get(live, &stats), HMDTRACK_ERROR_INVALID_ARGUMENT);  // struct_size 0
  EXPECT_EQ(hmdtrack_live_set_neutral_hold(live, 1), HMDTRACK_OK);
  EXPECT_EQ(hmdtrack_live_reset_session(live), HMDTRACK_OK);
  hmdtrack_live_destroy(live);  // running: stopped, then freed
  hmdtrack_live_destroy(nullptr);

  // A tracker over a recording takes no pushes.
  ASSERT_EQ(hmdtrack_live_create_replay(kRecording.c_str(), 0, 1.0, kModel.c_str(), &o, &live), HMDTRACK_OK) << last_error();
  EXPECT_EQ(hmdtrack_live_push(live, f.role, f.image.data(), f.image.size_bytes(), stride, f.timestamp, 0), HMDTRACK_ERROR_STATE);
  EXPECT_EQ(hmdtrack_live_end_of_stream(live), HMDTRACK_ERROR_STATE);
  hmdtrack_live_destroy(live);
  EXPECT_EQ(hmdtrack_live_create_replay(kRecording.c_str(), 1, 0.0, kModel.c_str(), &o, &live), HMDTRACK_ERROR_INVALID_ARGUMENT);
}

TEST(CApi, StatsSayWhereFramesOnAnotherClockWentAndAnOldCallersStructIsLeftAsItWas) {
  std::array<hmdtrack_camera, 3> cameras{};
  const std::vector<Pushed> frames = recording_frames(cameras);
  const hmdtrack_options o = one_thread();
  hmdtrack_live* live = nullptr;
  ASSERT_EQ(hmdtrack_live_create_push(cameras.data(), 3, kModel.c_str(), &o, &live), HMDTRACK_OK) << last_error();
  ASSERT_EQ(hmdtrack_live_start(live), HMDTRACK_OK) << last_error();
  // Two frames of one camera, the second stamped before the first (another clock), and no partner for either.
  const Pushed& f = frames[0];
  const int32_t stride = static_cast<int32_t>(f.image.stride());
  ASSERT_EQ(hmdtrack_live_push(live, f.role, f.image.data(), f.image.size_bytes(), stride, f.timestamp, 0), HMDTRACK_OK);
  ASSERT_EQ(hmdtrack_live_push(live, f.role, f.image.data(), f.image.size_bytes(), stride, f.timestamp - 1000, 0),
            HMDTRACK_OK);
  ASSERT_EQ(hmdtrack_live_end_of_stream(live), HMDTRACK_OK);
  Buffers b;
  EXPECT_EQ(hmdtrack_live_next(live, &b.r, 10'000'000'000), HMDTRACK_END) << last_error();
  hmdtrack_live_stats stats{};
  stats.struct_size = sizeof stats;
  ASSERT_EQ(hmdtrack_live_stats_get(live, &stats), HMDTRACK_OK);
  const auto k = static_cast<std::size_t>(f.role);
  EXPECT_EQ(stats.delivered, 2u);
  EXPECT_EQ(stats.out_of_order[k], 1u);
  EXPECT_EQ(stats.flushed[k] + stats.unmatched[k], 1u);  // the first, left without partners at the end
  EXPECT_EQ(stats.late, 0u);
  // A caller built before out_of_order, flushed and late were appended: its struct ends at encode_ns.
  hmdtrack_live_stats old{};
  std::memset(&old, 0xAB, sizeof old);
  old.struct_size = offsetof(hmdtrack_live_stats, out_of_order);
  ASSERT_EQ(hmdtrack_live_stats_get(live, &old), HMDTRACK_OK) << last_error();
  EXPECT_EQ(old.delivered, 2u);
  EXPECT_EQ(old.late, 0xABABABABABABABABu);  // not written: beyond the caller's struct
  hmdtrack_live_destroy(live);
}

TEST(CApi, AReplayedLiveTrackerGivesTheReplaysResults) {
  const hmdtrack_options o = one_thread(false);  // deterministic replay drops nothing, lossless or not
  hmdtrack_live* live = nullptr;
  ASSERT_EQ(hmdtrack_live_create_replay(kRecording.c_str(), 0, 1.0, kModel.c_str(), &o, &live), HMDTRACK_OK) << last_error();
  ASSERT_EQ(hmdtrack_live_start(live), HMDTRACK_OK) << last_error();
  Buffers b;
  b.r.y_capacity = 10;  // refused before a result is taken: the next call gets the first one
  EXPECT_EQ(hmdtrack_live_next(live, &b.r, 10'000'000'000), HMDTRACK_ERROR_BUFFER_TOO_SMALL);
  EXPECT_EQ(hmdtrack_live_latest(live, &b.r), HMDTRACK_ERROR_BUFFER_TOO_SMALL);
  b.r.y_capacity = 256;
  std::size_t k = 0;
  hmdtrack_status s;
  // INT64_MAX: as long as it takes (waited in slices: now + INT64_MAX ns would overflow the clock).
  while ((s = hmdtrack_live_next(live, &b.r, std::numeric_limits<int64_t>::max())) == HMDTRACK_OK) {
    expect_codes(b.r, k, 1e-6f);  // the recording's hold marked by the source, as the replay does
    ++k;
  }
  EXPECT_EQ(s, HMDTRACK_END) << last_error();
  EXPECT_EQ(k, expected().size());
  hmdtrack_live_stats stats{};
  stats.struct_size = sizeof stats;
  ASSERT_EQ(hmdtrack_live_stats_get(live, &stats), HMDTRACK_OK);
  EXPECT_EQ(stats.capture_dropped, 0u);
  hmdtrack_live_destroy(live);
  live = reinterpret_cast<hmdtrack_live*>(0x1);
  EXPECT_EQ(hmdtrack_live_create_replay("/nonexistent/recording", 0, 1.0, kModel.c_str(), &o, &live), HMDTRACK_ERROR);
  EXPECT_EQ(live, nullptr);
  EXPECT_NE(last_error().find("/nonexistent/recording"), std::string::npos) << last_error();
}

/// What a result callback got when it tried to stop and to destroy its own handle.
struct SelfStop {
  hmdtrack_live* live = nullptr;
  std::atomic<bool> tried{false};
  std::promise<std::pair<hmdtrack_status, std::string>> stop, destroy;
};

void stop_and_destroy_self(const hmdtrack_result*, void* user) {
  auto* self = static_cast<SelfStop*>(user);
  if (self->tried.exchange(true)) return;
  const hmdtrack_status s = hmdtrack_live_stop(self->live);
  self->stop.set_value({s, last_error()});
  hmdtrack_live_destroy(self->live);  // frees nothing here: the test goes on with the handle
  self->destroy.set_value({HMDTRACK_OK, last_error()});
}

TEST(CApi, ALiveHandlesOwnCallbackCannotStopOrDestroyItAndAHandleStartsOnce) {
  const hmdtrack_options o = one_thread(false);
  SelfStop self;
  ASSERT_EQ(hmdtrack_live_create_replay(kRecording.c_str(), 0, 1.0, kModel.c_str(), &o, &self.live), HMDTRACK_OK)
      << last_error();
  ASSERT_EQ(hmdtrack_live_on_result(self.live, stop_and_destroy_self, &self), HMDTRACK_OK);
  ASSERT_EQ(hmdtrack_live_start(self.live), HMDTRACK_OK) << last_error();
  auto stopped = self.stop.get_future();
  auto destroyed = self.destroy.get_future();
  ASSERT_EQ(destroyed.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  const std::string refused =
      "called from this handle's own result callback, on the pipeline thread it would have to wait for: call it "
      "from another thread";
  const auto [status, message] = stopped.get();
  EXPECT_EQ(status, HMDTRACK_ERROR_STATE);
  EXPECT_EQ(message, "hmdtrack_live_stop: " + refused);
  EXPECT_EQ(destroyed.get().second, "hmdtrack_live_destroy: " + refused);
  Buffers b;
  hmdtrack_status s;
  std::size_t k = 0;
  while ((s = hmdtrack_live_next(self.live, &b.r, std::numeric_limits<int64_t>::max())) == HMDTRACK_OK) ++k;
  EXPECT_EQ(s, HMDTRACK_END) << last_error();  // the handle lived on and delivered every result
  EXPECT_EQ(k, expected().size());
  ASSERT_EQ(hmdtrack_live_stop(self.live), HMDTRACK_OK) << last_error();  // from this thread it stops
  EXPECT_EQ(hmdtrack_live_start(self.live), HMDTRACK_ERROR_STATE);
  EXPECT_EQ(last_error(), "hmdtrack_live_start: stopped; a handle starts once (create a new one)");
  hmdtrack_live_destroy(self.live);
}

TEST(CApi, AV4l2CameraThatCannotBeOpenedIsNamed) {
  std::array<hmdtrack_v4l2_camera, 3> cams{};
  const char* devices[3] = {"/nonexistent/video0", "/nonexistent/video1", "/nonexistent/video2"};
  for (int k = 0; k < 3; ++k) cams[static_cast<std::size_t>(k)] = {devices[k], k, 128, 128, HMDTRACK_FORMAT_GRAY8, 90.0, -1};
  hmdtrack_live* live = reinterpret_cast<hmdtrack_live*>(0x1);
  EXPECT_EQ(hmdtrack_live_create_v4l2(cams.data(), 3, kModel.c_str(), nullptr, &live), HMDTRACK_ERROR);
  EXPECT_EQ(live, nullptr);
  EXPECT_NE(last_error().find("/nonexistent/video0"), std::string::npos) << last_error();
  std::array<hmdtrack_v4l2_camera, 3> bad = cams;
  bad[2].role = HMDTRACK_ROLE_MOUTH;
  EXPECT_EQ(hmdtrack_live_create_v4l2(bad.data(), 3, kModel.c_str(), nullptr, &live), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(last_error(), "hmdtrack_live_create_v4l2: cameras[2]: role 'mouth' twice");
  bad = cams;
  bad[0].rate_hz = std::numeric_limits<double>::infinity();
  EXPECT_EQ(hmdtrack_live_create_v4l2(bad.data(), 3, kModel.c_str(), nullptr, &live), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_NE(last_error().find("expected a positive size and rate"), std::string::npos) << last_error();
  cams[1].device = nullptr;
  EXPECT_EQ(hmdtrack_live_create_v4l2(cams.data(), 3, kModel.c_str(), nullptr, &live), HMDTRACK_ERROR_INVALID_ARGUMENT);
  EXPECT_EQ(last_error(), "hmdtrack_live_create_v4l2: cameras[1].device is NULL");
}

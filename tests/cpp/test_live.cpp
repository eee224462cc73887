// SPDX-License-Identifier: Apache-2.0
// The real-time pipeline: frame pool, queues and their drop policies, sources, the threaded tracker
// against the single-threaded replay tracker, teardown under load, allocations on the hot path.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <new>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "hmdtrack/encoder.hpp"
#include "hmdtrack/error.hpp"
#include "hmdtrack/frame.hpp"
#include "hmdtrack/live_tracker.hpp"
#include "hmdtrack/model_package.hpp"
#include "hmdtrack/queue.hpp"
#include "hmdtrack/recording.hpp"
#include "hmdtrack/source.hpp"
#include "hmdtrack/tracker.hpp"

#if defined(__linux__)
#include <pthread.h>
#include <sched.h>
#endif

namespace fs = std::filesystem;
using namespace hmdtrack;
using namespace std::chrono_literals;

// Every operator new of the test binary is counted while `g_counting` is set (all threads).
static std::atomic<bool> g_counting{false};
static std::atomic<std::uint64_t> g_allocations{0};
void* operator new(std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
  return std::malloc(n == 0 ? 1 : n);
}
// Every plain delete pairs with the news above (the sanitizers check that they match).
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }

namespace {

const fs::path kRecording = fs::path(HMDTRACK_SOURCE_DIR) / "tests" / "fixtures" / "sim-real";
const fs::path kModel = fs::path(HMDTRACK_SOURCE_DIR) / "models" / "default";

/// Under ThreadSanitizer, ONNX Runtime (not instrumented) runs on the calling thread only.
LiveTrackerOptions base_options() {
  LiveTrackerOptions options;
  if (const char* t = std::getenv("HMDTRACK_TEST_ORT_THREADS")) options.encoder.intra_op_threads = std::atoi(t);
  return options;
}

/// A push source declaring the bundled recording's headset cameras, and each one's first image.
std::unique_ptr<PushSource> bundled_push_source(std::array<Image, 3>& images) {
  std::vector<SourceCamera> cams;
  RecordingReader rec(kRecording);
  for (CameraRole role : kHeadsetRoles) {
    const auto& c = rec.cameras()[rec.camera_for_role(role)];
    cams.push_back({role, c.width, c.height, c.format, c.rate_hz});
    rec.read_image(rec.camera_for_role(role), 0, images[static_cast<std::size_t>(role)]);
  }
  return std::make_unique<PushSource>(cams);
}

/// A width × height gray8 frame of `role` at `pixels`, rows of `stride` bytes, captured at `t`.
Frame frame_of(CameraRole role, const std::uint8_t* pixels, int width, int height, int stride, Timestamp t) {
  Frame f;
  f.role = role;
  f.width = width;
  f.height = height;
  f.stride = stride;
  f.data = pixels;
  f.device_ns = t;
  return f;
}

Frame frame_of(const Image& im, CameraRole role, Timestamp t) {
  Frame f = frame_of(role, im.data(), im.width(), im.height(), static_cast<int>(im.stride()), t);
  f.format = im.format();
  return f;
}

/// The 4 × 4 mouth frame of the PushSource tests.
Frame small_mouth(const std::uint8_t* pixels, Timestamp t) { return frame_of(CameraRole::mouth, pixels, 4, 4, 4, t); }

}  // namespace

TEST(FramePool, HandsOutEachBufferOnceAndTakesItBackWithTheLastReference) {
  FramePool pool(2, 16);
  FrameRef a = pool.acquire(), b = pool.acquire();
  ASSERT_TRUE(a && b);
  EXPECT_NE(a->data, b->data);
  EXPECT_FALSE(pool.acquire());  // exhausted: never grows
  EXPECT_EQ(pool.exhausted(), 1u);
  FrameRef a2 = a;  // a second reference
  a.reset();
  EXPECT_EQ(pool.in_use(), 2u);
  a2.reset();
  EXPECT_EQ(pool.in_use(), 1u);
  FrameRef c = pool.acquire();
  EXPECT_TRUE(c);
  FrameRef moved = std::move(c);
  EXPECT_FALSE(c);
  EXPECT_EQ(pool.in_use(), 2u);
}

TEST(FramePool, CopiesAFramePackingItsRowsOrTakingTheYPlaneOfYuyv) {
  FramePool pool(1, 12);
  // 3 × 2 gray8 rows 5 bytes apart (two of padding), then the same as YUYV (Y, then U or V: 100 + x).
  const std::uint8_t gray[] = {1, 2, 3, 0, 0, 4, 5, 6, 0, 0};
  Frame f = frame_of(CameraRole::eye_left, gray, 3, 2, 5, 41);
  f.host_ns = 42;
  f.sequence = 9;
  FrameRef a = pool.copy(f);
  ASSERT_TRUE(a);
  EXPECT_EQ(a->stride, 3);
  EXPECT_EQ(a->data, a.mutable_data());  // the pool's buffer, not the caller's memory
  EXPECT_EQ(std::vector<std::uint8_t>(a->data, a->data + 6), (std::vector<std::uint8_t>{1, 2, 3, 4, 5, 6}));
  EXPECT_EQ(a->role, CameraRole::eye_left);
  EXPECT_EQ(a->host_ns, 42);
  EXPECT_EQ(a->device_ns, 41);
  EXPECT_EQ(a->sequence, 9u);
  EXPECT_FALSE(pool.copy(f));  // the one buffer is in use: empty, counted
  EXPECT_EQ(pool.exhausted(), 1u);
  a.reset();
  const std::uint8_t yuyv[] = {1, 100, 2, 101, 3, 102, 0, 4, 100, 5, 101, 6, 102, 0};
  Frame y = f;
  y.format = PixelFormat::yuyv;
  y.stride = 7;
  y.data = yuyv;
  FrameRef luma = pool.copy(y, /*y_plane=*/true);
  ASSERT_TRUE(luma);
  EXPECT_EQ(luma->format, PixelFormat::gray8);
  EXPECT_EQ(luma->stride, 3);
  EXPECT_EQ(std::vector<std::uint8_t>(luma->data, luma->data + 6), (std::vector<std::uint8_t>{1, 2, 3, 4, 5, 6}));
  luma.reset();
  FrameRef whole = pool.copy(y);  // without y_plane: both bytes of each pixel, still packed
  ASSERT_TRUE(whole);
  EXPECT_EQ(whole->format, PixelFormat::yuyv);
  EXPECT_EQ(whole->stride, 6);
  EXPECT_EQ(std::vector<std::uint8_t>(whole->data, whole->data + 12),
            (std::vector<std::uint8_t>{1, 100, 2, 101, 3, 102, 4, 100, 5, 101, 6, 102}));
  whole.reset();
  Frame big = f;
  big.width = 7;  // 14 bytes: more than a buffer holds
  big.stride = 7;
  EXPECT_THROW(pool.copy(big), Error);
}

TEST(FramePool, LentMemoryIsReleasedByItsOwner) {
  int released = 0;
  {
    Frame f;
    f.width = 4;
    FrameRef r = lend_frame(f, [](void* ctx) { ++*static_cast<int*>(ctx); }, &released);
    FrameRef copy = r;
    r.reset();
    EXPECT_EQ(released, 0);
  }
  EXPECT_EQ(released, 1);
}

TEST(FramePool, LendsRecordsWithoutAllocating) {
  FramePool records(2, 0);
  int released = 0;
  auto release = [](void* ctx) { ++*static_cast<int*>(ctx); };
  std::uint8_t pixels[4] = {1, 2, 3, 4};
  Frame f;
  f.width = 4;
  f.height = 1;
  f.stride = 4;
  f.data = pixels;
  f.sequence = 7;
  FrameRef a = records.lend(f, release, &released);
  FrameRef b = records.lend(f, release, &released);
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->data, pixels);
  EXPECT_EQ(a->sequence, 7u);
  EXPECT_EQ(a.mutable_data(), nullptr);  // lent memory is not the pool's to write
  // No record free: the lender gets its memory back at once and nothing is delivered.
  EXPECT_FALSE(records.lend(f, release, &released));
  EXPECT_EQ(released, 1);
  EXPECT_EQ(records.exhausted(), 1u);
  FrameRef copy = a;
  a.reset();
  EXPECT_EQ(released, 1);
  copy.reset();  // the last reference: released, and the record is free again
  EXPECT_EQ(released, 2);
  EXPECT_EQ(records.in_use(), 1u);
  FrameRef c = records.acquire();  // a reused record carries no stale release
  ASSERT_TRUE(c);
  c.reset();
  EXPECT_EQ(released, 2);
}

TEST(BoundedQueue, DropPoliciesCountWhatTheyDrop) {
  BoundedQueue<int> oldest(2, DropPolicy::drop_oldest);
  for (int i = 0; i < 5; ++i) oldest.push(i);
  EXPECT_EQ(oldest.dropped(), 3u);
  EXPECT_EQ(*oldest.try_pop(), 3);
  EXPECT_EQ(*oldest.try_pop(), 4);
  EXPECT_FALSE(oldest.try_pop());

  BoundedQueue<int> latest(4, DropPolicy::keep_latest);
  for (int i = 0; i < 3; ++i) latest.push(i);
  EXPECT_EQ(latest.size(), 1u);
  EXPECT_EQ(*latest.try_pop(), 2);
  EXPECT_EQ(latest.dropped(), 2u);

  BoundedQueue<int> block(1, DropPolicy::block);
  block.push(1);
  std::thread producer([&] { block.push(2); });  // waits for room
  std::this_thread::sleep_for(20ms);
  EXPECT_EQ(*block.pop(1s), 1);
  producer.join();
  EXPECT_EQ(*block.pop(1s), 2);
  EXPECT_EQ(block.dropped(), 0u);
  block.close();
  EXPECT_FALSE(block.push(3));
  EXPECT_FALSE(block.pop(10ms));
}

TEST(BoundedQueue, CloseWakesABlockedProducer) {
  BoundedQueue<int> q(1, DropPolicy::block);
  q.push(1);
  std::atomic<bool> returned{false};
  std::thread producer([&] {
    EXPECT_FALSE(q.push(2));
    returned = true;
  });
  std::this_thread::sleep_for(20ms);
  EXPECT_FALSE(returned);
  q.close();
  producer.join();
  EXPECT_TRUE(returned);
}

TEST(BoundedQueue, SpinningPopTakesWhatArrivesAndStillSleepsAfterwards) {
  BoundedQueue<int> q(2, DropPolicy::block);
  // An item pushed while pop() spins is taken.
  std::thread early([&] {
    std::this_thread::sleep_for(2ms);
    q.push(7);
  });
  EXPECT_EQ(q.pop(1s, 50ms), std::optional<int>(7));
  early.join();
  // One pushed after the spin is over is taken by the sleeping wait that follows it.
  std::thread late([&] {
    std::this_thread::sleep_for(30ms);
    q.push(8);
  });
  EXPECT_EQ(q.pop(2s, 1ms), std::optional<int>(8));
  late.join();
  // An empty queue spins, then times out; a closed one ends the spin at once.
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(q.pop(5ms, 2ms));
  EXPECT_GE(std::chrono::steady_clock::now() - t0, 5ms);
  q.close();
  const auto t1 = std::chrono::steady_clock::now();
  EXPECT_FALSE(q.pop(10s, 10s));
  EXPECT_LT(std::chrono::steady_clock::now() - t1, 1s);
}

TEST(LiveTracker, DeterministicReplayGivesTheReplayTrackersResults) {
  std::vector<TrackResult> expected;
  {
    TrackerOptions reference;
    reference.encoder = base_options().encoder;
    Tracker replay(kRecording, kModel, reference);
    TrackResult r;
    while (replay.next(r)) expected.push_back(r);
  }
  LiveTrackerOptions options = base_options();
  options.capture_policy = DropPolicy::block;  // deterministic: nothing dropped
  options.sync_queue = 16;                     // as the replay tracker's synchronizer
  LiveTracker live(std::make_unique<ReplaySource>(kRecording), kModel, options);
  live.start();
  std::vector<LiveResult> got;
  LiveResult r;
  while (true) {  // finished() read once a turn: a result may come between a next() that timed out and it
    const bool done = live.finished();
    if (live.next(r, done ? 0ns : 50ms)) {
      got.push_back(r);
    } else if (done) {
      break;
    }
  }
  live.stop();
  ASSERT_EQ(got.size(), expected.size());
  const std::optional<Timestamp> hold_end = neutral_hold_end(RecordingReader(kRecording));
  ASSERT_TRUE(hold_end.has_value());  // the bundled recording opens with a neutral hold
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].sequence, i);
    EXPECT_EQ(got[i].timestamp, expected[i].timestamp);
    EXPECT_EQ(got[i].neutral_hold, got[i].timestamp < *hold_end) << i;
    EXPECT_EQ(expected[i].neutral_hold, got[i].neutral_hold) << i;
    EXPECT_EQ(got[i].z_dim, 256);
    for (int k = 0; k < 256; ++k) ASSERT_NEAR(got[i].z[k], expected[i].z[k], 1e-6) << i << " " << k;
    EXPECT_GT(got[i].confidence, 0.0f);
    EXPECT_LE(got[i].confidence, 1.0f);
    EXPECT_GE(got[i].latency_ns, got[i].encode_ns);
  }
  const LiveStats s = live.stats();
  EXPECT_EQ(s.frames_in, 172u);
  // Every result's encoder run is counted (one per result), warm-up runs not: their times add up.
  EXPECT_EQ(s.results, got.size());
  std::uint64_t encode_ns = 0;
  for (const LiveResult& g : got) encode_ns += static_cast<std::uint64_t>(g.encode_ns);
  EXPECT_EQ(s.encode_ns, encode_ns);
  EXPECT_EQ(s.capture_dropped, 0u);
  EXPECT_EQ(s.sync.unmatched, (std::array<std::uint64_t, 3>{5, 5, 6}));
}

TEST(LiveTracker, PushedFramesAndNoAllocationPerFrame) {
  std::array<Image, 3> images;
  auto source = bundled_push_source(images);
  PushSource* push = source.get();
  const std::vector<SourceCamera> cams = push->cameras();  // (here: a copy is an allocation)
  LiveTrackerOptions options = base_options();
  options.capture_policy = DropPolicy::block;
  // ONNX Runtime on the calling thread: its thread pool's own allocations vary with timing.
  options.encoder.intra_op_threads = 1;
  LiveTracker live(std::move(source), kModel, options);
  std::atomic<int> callbacks{0};
  live.on_result([&](const LiveResult&) { ++callbacks; });
  live.start();
  std::atomic<int> released{0};
  auto push_set = [&](int k) {
    const Timestamp t = 1'000'000'000 + static_cast<Timestamp>(k) * 11'111'111;
    for (CameraRole role : kHeadsetRoles) {
      const Image& im = images[static_cast<std::size_t>(role)];
      if (role != CameraRole::mouth) {
        ASSERT_TRUE(push->push(frame_of(im, role, t)));
        continue;
      }
      // The mouth camera's frames are lent (zero-copy, as V4L2's mmap buffers and numpy arrays are).
      ASSERT_TRUE(push->push_lent(frame_of(im, role, t), [](void* n) { ++*static_cast<std::atomic<int>*>(n); }, &released));
    }
  };
  LiveResult r;
  for (int k = 0; k < 20; ++k) {  // warm-up: ONNX Runtime's first runs, first results
    push_set(k);
    ASSERT_TRUE(live.next(r, 5s));
  }
  g_allocations = 0;
  g_counting = true;
  for (int k = 20; k < 60; ++k) {
    push_set(k);
    ASSERT_TRUE(live.next(r, 5s));
  }
  g_counting = false;
  const std::uint64_t pipeline = g_allocations.load();
  // ONNX Runtime's own Run() allocates (its execution frame), whatever the caller does: measured on
  // the bare encoder, the same number per run must be all the pipeline allocates.
  ModelPackage package = ModelPackage::load(kModel);
  Encoder bare(package, options.encoder);
  for (int k = 0; k < 20; ++k) bare.run();  // warmed up as the pipeline was (a TSan run on a loaded machine
                                            // once counted 5 more in 40 runs after 5 warm-up runs)
  g_allocations = 0;
  g_counting = true;
  for (int k = 0; k < 40; ++k) bare.run();
  g_counting = false;
  const std::uint64_t ort = g_allocations.load();
  EXPECT_EQ(pipeline, ort) << "operator new calls while 40 headset frames went through: " << pipeline
                           << ", of which ONNX Runtime's 40 runs account for " << ort;
  EXPECT_EQ(r.sequence, 59u);
  EXPECT_EQ(callbacks.load(), 60);
  EXPECT_GE(released.load(), 59);  // every lent frame handed back (the newest may still be held)
  LiveResult newest;
  ASSERT_TRUE(live.latest(newest));
  EXPECT_EQ(newest.sequence, 59u);
  live.stop();
}

TEST(Encoder, EachSlotKeepsItsOwnInputsAndOutputs) {
  ModelPackage package = ModelPackage::load(kModel);
  Encoder one(package, base_options().encoder);
  EncoderOptions three_slots = base_options().encoder;
  three_slots.slots = 3;
  Encoder three(package, three_slots);
  ASSERT_EQ(three.slots(), 3);
  const int ny = three.y_dim();
  // Three different headset frames (a pattern per slot). A session-normalized encoder's statistics
  // follow the order of the runs, whatever the slots: the one-slot encoder runs the frames in the
  // order the three-slot one will.
  auto fill = [](float* x, std::size_t n, int slot) {
    for (std::size_t k = 0; k < n; ++k) x[k] = 0.5f + 0.3f * std::sin(0.37f * static_cast<float>(k) * static_cast<float>(slot + 1));
  };
  const std::array<int, 3> order{2, 0, 1};
  std::vector<std::vector<float>> expected(3);
  for (int slot : order) {
    for (CameraRole role : kHeadsetRoles) {
      fill(one.input(role), one.input_size(role), slot);
      fill(three.input(role, slot), three.input_size(role), slot);
    }
    one.run();
    expected[static_cast<std::size_t>(slot)].assign(one.mu(), one.mu() + ny);
  }
  for (int slot : order) three.run(slot);
  for (int slot = 0; slot < 3; ++slot) {
    for (int i = 0; i < ny; ++i) ASSERT_EQ(three.mu(slot)[i], expected[static_cast<std::size_t>(slot)][static_cast<std::size_t>(i)]) << slot << " " << i;
  }
  EXPECT_NE(expected[0][0], expected[1][0]);
  EXPECT_THROW(three.input(CameraRole::mouth, 3), std::out_of_range);
  EXPECT_THROW(three.input(CameraRole::rig, 0), Error);
}

TEST(LiveTracker, ATimedNeutralHoldSpansTheFramesStampedWithinIt) {
  std::array<Image, 3> images;
  auto source = bundled_push_source(images);
  PushSource* push = source.get();
  LiveTrackerOptions options = base_options();
  options.capture_policy = DropPolicy::block;
  LiveTracker live(std::move(source), kModel, options);
  EXPECT_THROW(live.hold_neutral_for(0ns), Error);
  EXPECT_THROW(live.hold_neutral_for(-5ms), Error);
  constexpr Timestamp kPeriod = 11'111'111;  // 90 Hz
  std::vector<bool> held;
  auto run_set = [&](int k) {  // one set, its result taken before the next: a call between two lands between them
    for (CameraRole role : kHeadsetRoles) {
      const Image& im = images[static_cast<std::size_t>(role)];
      ASSERT_TRUE(push->push(frame_of(im, role, 1'000'000'000 + k * kPeriod)));
    }
    LiveResult r;
    ASSERT_TRUE(live.next(r, 5s));
    held.push_back(r.neutral_hold);
  };
  live.hold_neutral_for(100ms);  // before start: from the first set, 1,000 ms, up to 1,100 ms (sets 0-9)
  live.start();
  for (int k = 0; k < 16; ++k) run_set(k);
  live.hold_neutral_for(50ms);  // a second hold, from set 16's 1,177.8 ms: sets 16-20
  for (int k = 16; k < 24; ++k) run_set(k);
  live.hold_neutral_for(1s);  // ended early by set_neutral_hold(false) after set 26
  for (int k = 24; k < 27; ++k) run_set(k);
  live.set_neutral_hold(false);
  for (int k = 27; k < 30; ++k) run_set(k);
  live.stop();
  std::vector<bool> want(30, false);
  for (int k : {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 17, 18, 19, 20, 24, 25, 26}) want[static_cast<std::size_t>(k)] = true;
  EXPECT_EQ(held, want);
}

TEST(LiveTracker, ACallbacksErrorEndsTheRunAndReachesTheCaller) {
  LiveTrackerOptions options = base_options();
  options.capture_policy = DropPolicy::block;
  ReplayOptions replay;
  replay.loop = true;
  LiveTracker live(std::make_unique<ReplaySource>(kRecording, replay), kModel, options);
  std::atomic<int> calls{0};
  live.on_result([&](const LiveResult& r) {
    ++calls;
    if (r.sequence == 5) throw Error("the integrator's callback failed");
  });
  live.start();
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  std::string error;
  LiveResult r;
  try {
    while (std::chrono::steady_clock::now() < deadline) {
      if (live.finished()) break;
      live.next(r, 10ms);
    }
  } catch (const Error& e) {
    error = e.what();
  }
  if (error.empty()) {  // finished() saw the end first: next() or finished() still says why
    try {
      live.finished();
      live.next(r, 0ns);
    } catch (const Error& e) {
      error = e.what();
    }
  }
  EXPECT_EQ(error, "the integrator's callback failed");
  live.stop();  // returns: the stages behind the failed one have run dry
  EXPECT_EQ(calls.load(), 6);
}

TEST(LiveTracker, ItsOwnCallbackCannotStopItAndStartsAndCallbacksAreSetOnce) {
  LiveTracker live(std::make_unique<ReplaySource>(kRecording), kModel, base_options());
  std::promise<std::string> refused;
  std::atomic<bool> asked{false};
  live.on_result([&](const LiveResult&) {
    if (asked.exchange(true)) return;
    try {
      live.stop();  // would join the thread it runs on
      refused.set_value("");
    } catch (const Error& e) {
      refused.set_value(e.what());
    }
  });
  live.start();
  auto answer = refused.get_future();
  ASSERT_EQ(answer.wait_for(10s), std::future_status::ready);
  EXPECT_EQ(answer.get(),
            "LiveTracker: stop() from its own result callback or sink, on the pipeline thread, which it would have "
            "to wait for: stop it from another thread");
  EXPECT_THROW(live.on_result([](const LiveResult&) {}), Error);  // after start(): the pipeline reads it unlocked
  EXPECT_THROW(live.add_sink(nullptr), Error);
  EXPECT_THROW(live.start(), Error);
  live.stop();  // from this thread: it ends
  live.stop();
  try {
    live.start();
    FAIL() << "a stopped tracker started again";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "LiveTracker: stopped; a tracker starts once (make a new one to track again)");
  }
}

TEST(LiveTrackerDeathTest, DestroyedByItsOwnCallbackItAbortsWithAMessage) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_DEATH(
      {
        auto* live = new LiveTracker(std::make_unique<ReplaySource>(kRecording), kModel, base_options());
        live->on_result([live](const LiveResult&) { delete live; });
        live->start();
        std::this_thread::sleep_for(30s);
      },
      "a LiveTracker destroyed from its own result callback or sink");
}

TEST(LiveTracker, PushedFramesWaitForAStalledPipelineInsteadOfRunningOutOfBuffers) {
  std::array<Image, 3> images;
  auto source = bundled_push_source(images);
  PushSource* push = source.get();
  LiveTrackerOptions options = base_options();
  options.capture_policy = DropPolicy::block;  // back-pressure: push() waits while the queue is full
  LiveTracker live(std::move(source), kModel, options);
  std::promise<void> go;
  std::shared_future<void> released = go.get_future().share();
  live.on_result([released](const LiveResult&) { released.wait(); });  // the first result stalls it all
  live.start();
  constexpr int kSets = 30;  // 90 frames: more than the capture queue, the synchronizer and the slots hold
  std::atomic<int> refused{0}, pushed{0};
  std::thread pusher([&] {
    for (int k = 0; k < kSets; ++k) {
      const Timestamp t = 1'000'000'000 + static_cast<Timestamp>(k) * 11'111'111;
      for (CameraRole role : kHeadsetRoles) {
        const Image& im = images[static_cast<std::size_t>(role)];
        if (!push->push(frame_of(im, role, t))) ++refused;
        ++pushed;
      }
    }
  });
  std::this_thread::sleep_for(300ms);  // the pusher fills everything and blocks on the full queue
  EXPECT_LT(pushed.load(), 3 * kSets) << "the stalled pipeline should have held the pusher back";
  go.set_value();
  pusher.join();
  LiveResult r;
  int results = 0;
  while (results < kSets && live.next(r, 5s)) ++results;
  live.stop();
  EXPECT_EQ(refused.load(), 0);
  EXPECT_EQ(live.stats().source.pool_exhausted, 0u);
  EXPECT_EQ(results, kSets);
}

TEST(LiveTracker, StartsAndStopsUnderLoadWithoutHangingOrLeaking) {
  for (int i = 0; i < 100; ++i) {
    ReplayOptions replay;
    replay.realtime = true;
    replay.speed = 4.0;
    replay.loop = true;
    LiveTracker live(std::make_unique<ReplaySource>(kRecording, replay), kModel, base_options());
    live.start();
    std::this_thread::sleep_for(std::chrono::microseconds(200 * (i % 10)));
    live.stop();  // must return with frames in flight, mid-inference or mid-sleep
  }
}

#if defined(__linux__)
namespace {

std::vector<int> cpus_of(const cpu_set_t& set) {
  std::vector<int> cpus;
  for (int cpu = 0; cpu < CPU_SETSIZE; ++cpu) {
    if (CPU_ISSET(cpu, &set)) cpus.push_back(cpu);
  }
  return cpus;
}

std::vector<int> this_threads_cpus() {
  cpu_set_t set;
  CPU_ZERO(&set);
  EXPECT_EQ(pthread_getaffinity_np(pthread_self(), sizeof set, &set), 0);
  return cpus_of(set);
}

/// The CPUs each of this process's threads may run on, by thread name (/proc/self/task).
std::map<std::string, std::vector<int>> cpus_by_thread_name() {
  std::map<std::string, std::vector<int>> out;
  for (const auto& task : fs::directory_iterator("/proc/self/task")) {
    std::ifstream comm(task.path() / "comm");
    std::string name;
    if (!std::getline(comm, name)) continue;  // the thread has just ended
    cpu_set_t set;
    CPU_ZERO(&set);
    if (sched_getaffinity(std::stoi(task.path().filename().string()), sizeof set, &set) == 0) out[name] = cpus_of(set);
  }
  return out;
}

}  // namespace

TEST(LiveTracker, PinsTheInferenceThreadAloneOnTheLastCpuAndDeliversOnThePipelineThread) {
  const std::vector<int> cpus = this_threads_cpus();
  if (cpus.size() < 2) GTEST_SKIP() << "needs two CPUs";
  LiveTrackerOptions options = base_options();
  options.encoder.intra_op_threads = 1;  // kAutoCpu pins only then
  options.capture_policy = DropPolicy::block;
  ReplayOptions replay;
  replay.loop = true;
  std::promise<std::pair<std::string, std::vector<int>>> seen;  // before the tracker: it outlives the callback
  std::atomic<bool> once{false};
  auto callback = seen.get_future();
  LiveTracker live(std::make_unique<ReplaySource>(kRecording, replay), kModel, options);
  live.on_result([&](const LiveResult&) {
    if (once.exchange(true)) return;
    char name[16] = {};
    pthread_getname_np(pthread_self(), name, sizeof name);
    seen.set_value({name, this_threads_cpus()});
  });
  live.start();
  const std::vector<int> rest(cpus.begin(), cpus.end() - 1);
  EXPECT_EQ(live.inference_cpu(), cpus.back());
  EXPECT_EQ(this_threads_cpus(), cpus) << "start() gives the caller back its own CPUs";
  ASSERT_EQ(callback.wait_for(10s), std::future_status::ready);  // every thread has named itself by then
  const auto [name, callback_cpus] = callback.get();
  auto threads = cpus_by_thread_name();
  EXPECT_EQ(threads["hmdtrack-infer"], std::vector<int>{cpus.back()});
  EXPECT_EQ(threads["hmdtrack-sync"], rest);
  EXPECT_EQ(threads["hmdtrack-replay"], rest);
  EXPECT_EQ(name, "hmdtrack-sync") << "results are delivered on the pipeline thread, not the encoder's";
  EXPECT_EQ(callback_cpus, rest);
  live.stop();
}

TEST(LiveTracker, PinsNothingWhenAskedNotToOrWhenOnnxRuntimeTakesSeveralThreads) {
  const std::vector<int> cpus = this_threads_cpus();
  for (auto [threads, cpu] : {std::pair{1, kAnyCpu}, std::pair{2, kAutoCpu}}) {
    LiveTrackerOptions options;
    options.encoder.intra_op_threads = threads;
    options.inference_cpu = cpu;
    LiveTracker live(std::make_unique<ReplaySource>(kRecording), kModel, options);
    live.start();
    EXPECT_EQ(live.inference_cpu(), kAnyCpu) << threads;
    LiveResult r;
    ASSERT_TRUE(live.next(r, 10s));  // every thread has named itself by then
    auto named = cpus_by_thread_name();
    EXPECT_EQ(named["hmdtrack-infer"], cpus) << threads;
    EXPECT_EQ(named["hmdtrack-sync"], cpus) << threads;
    live.stop();
  }
}

TEST(LiveTracker, RefusesAnInferenceCpuTheCallerMayNotUse) {
  const std::vector<int> cpus = this_threads_cpus();
  LiveTrackerOptions options = base_options();
  options.inference_cpu = cpus.back() + 1;  // beyond the last allowed one
  LiveTracker live(std::make_unique<ReplaySource>(kRecording), kModel, options);
  try {
    live.start();
    FAIL() << "start() accepted CPU " << options.inference_cpu;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("inference_cpu " + std::to_string(options.inference_cpu) + " is not among"),
              std::string::npos)
        << e.what();
  }
  EXPECT_EQ(this_threads_cpus(), cpus);
  live.stop();  // nothing was started: returns
  options.inference_cpu = -7;
  LiveTracker odd(std::make_unique<ReplaySource>(kRecording), kModel, options);
  EXPECT_THROW(odd.start(), Error);
}
#endif

TEST(PushSource, RefusesWhatWasNotDeclared) {
  PushSource push({{CameraRole::mouth, 4, 4, PixelFormat::gray8, 90.0}});
  std::uint8_t pixels[16] = {};
  EXPECT_FALSE(push.push(small_mouth(pixels, 1)));  // not started
  push.start([](FrameRef) {});
  int released = 0;
  const auto release = [](void* n) { ++*static_cast<int*>(n); };
  // Each refusal, copied and lent: a lent frame refused is handed back at once.
  const std::vector<std::pair<Frame, const char*>> refused = {
      {frame_of(CameraRole::eye_left, pixels, 4, 4, 4, 1), "no camera with role 'eye_left'"},
      {frame_of(CameraRole::mouth, pixels, 4, 4, 2, 1), "stride 2 is less than a row of 4 bytes"},
      {frame_of(CameraRole::mouth, pixels, 4, 3, 4, 1), "frame is 4x3 gray8, declared 4x4 gray8"},  // short: would overread
      {frame_of(CameraRole::mouth, pixels, 2, 8, 2, 1), "frame is 2x8 gray8, declared 4x4 gray8"},
      {frame_of(CameraRole::mouth, nullptr, 4, 4, 4, 1), "no image data"},
  };
  for (const auto& [frame, why] : refused) {
    for (bool lend : {false, true}) {
      try {
        lend ? push.push_lent(frame, release, &released) : push.push(frame);
        ADD_FAILURE() << "taken: " << why;
      } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << e.what();
      }
    }
  }
  Frame gray16 = small_mouth(pixels, 1);
  gray16.format = PixelFormat::gray16;
  gray16.stride = 8;
  EXPECT_THROW(push.push(gray16), Error);
  EXPECT_EQ(released, static_cast<int>(refused.size()));
  EXPECT_EQ(push.stats().delivered, 0u);
  EXPECT_TRUE(push.push(small_mouth(pixels, 1)));
}

TEST(PushSource, NumbersCopiedAndLentFramesInOneSequenceAndStopsOnlyWhenNoPushRuns) {
  PushSource push({{CameraRole::mouth, 4, 4, PixelFormat::gray8, 90.0}});
  std::uint8_t pixels[16] = {};
  std::vector<std::uint64_t> sequence;
  std::promise<void> entered, let_go;
  std::shared_future<void> go = let_go.get_future().share();
  push.start([&](FrameRef f) {
    sequence.push_back(f->sequence);
    if (sequence.size() == 4) {  // the fourth delivery blocks, as a full queue's back-pressure would
      entered.set_value();
      go.wait();
    }
  });
  Frame lent = small_mouth(pixels, 2);
  lent.sequence = 99;  // the caller's number is not the source's: replaced
  EXPECT_TRUE(push.push(small_mouth(pixels, 1)));
  EXPECT_TRUE(push.push_lent(lent, nullptr, nullptr));
  EXPECT_TRUE(push.push(small_mouth(pixels, 3)));
  EXPECT_EQ(sequence, (std::vector<std::uint64_t>{0, 1, 2}));
  std::thread camera([&] { EXPECT_TRUE(push.push(small_mouth(pixels, 4))); });
  entered.get_future().wait();
  std::atomic<bool> stopped{false};
  std::thread stopper([&] {
    push.stop();  // FrameSource's contract: returns once no sink call runs
    stopped = true;
  });
  std::this_thread::sleep_for(50ms);
  EXPECT_FALSE(stopped.load());  // the fourth push is still in the sink
  let_go.set_value();
  stopper.join();
  camera.join();
  EXPECT_TRUE(stopped.load());
  EXPECT_FALSE(push.push(small_mouth(pixels, 5)));  // stopped: not delivered
  EXPECT_EQ(sequence.size(), 4u);
}

TEST(PushSource, FinishesAfterTheEndOfStreamOnceThePushesRunningThenHaveDelivered) {
  PushSource push({{CameraRole::mouth, 4, 4, PixelFormat::gray8, 90.0}});
  std::uint8_t pixels[16] = {};
  std::promise<void> entered, let_go;
  std::shared_future<void> go = let_go.get_future().share();
  std::atomic<int> delivered{0};
  push.start([&](FrameRef) {  // the first frame's delivery blocks, as a full queue's back-pressure would
    if (delivered++ == 0) {
      entered.set_value();
      go.wait();
    }
  });
  EXPECT_FALSE(push.finished());
  std::thread camera([&] { EXPECT_TRUE(push.push(small_mouth(pixels, 1))); });
  entered.get_future().wait();
  push.end_of_stream();
  EXPECT_FALSE(push.finished());  // a push is still delivering: its frame is not in the queue yet
  EXPECT_FALSE(push.push(small_mouth(pixels, 2)));  // after the end: not delivered
  Frame lent = small_mouth(pixels, 3);
  int released = 0;
  EXPECT_FALSE(push.push_lent(lent, [](void* n) { ++*static_cast<int*>(n); }, &released));
  EXPECT_EQ(released, 1);  // handed back at once
  let_go.set_value();
  camera.join();
  EXPECT_TRUE(push.finished());
  EXPECT_EQ(delivered.load(), 1);
  EXPECT_EQ(push.stats().delivered, 1u);
}

// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Capture sources behind one interface: recordings replayed (real-time or deterministic), and
/// frames an integrator's camera HAL pushes. Replay is just another capture backend (Monado's
/// euroc_player, librealsense's playback device).
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hmdtrack/frame.hpp"
#include "hmdtrack/recording.hpp"
#include "hmdtrack/types.hpp"

namespace hmdtrack {

/// @brief What a source says about one of its cameras.
struct SourceCamera {
  CameraRole role = CameraRole::mouth;
  int width = 0;
  int height = 0;
  PixelFormat format = PixelFormat::gray8;
  double rate_hz = 0.0;
};

/// @brief Counters of a source.
struct SourceStats {
  std::uint64_t delivered = 0;       ///< frames handed to the sink
  std::uint64_t pool_exhausted = 0;  ///< frames lost because every pool buffer was still in use
  std::uint64_t late = 0;            ///< real-time replay: frames delivered more than 1 ms after their time
  std::uint64_t loops = 0;           ///< replay: times the recording started over
};

/// Receives frames, on the source's thread. It should return quickly (queue the frame).
using FrameSink = std::function<void(FrameRef)>;

/// @brief A producer of camera frames. start() begins delivering to the sink on the source's own
/// thread(s); stop() returns once no sink call is running or will run.
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual std::vector<SourceCamera> cameras() const = 0;
  virtual void start(FrameSink sink) = 0;
  virtual void stop() = 0;
  /// A finite source (a replay without loop) has delivered everything.
  virtual bool finished() const = 0;
  virtual SourceStats stats() const = 0;
  /// The instant before which the source's session holds the wearer's face at rest (a recording's
  /// `neutral_hold_end_ns`): its headset frames stamped earlier are a neutral hold. None: the integrator
  /// marks holds itself (LiveTracker::set_neutral_hold).
  virtual std::optional<Timestamp> neutral_hold_end() const { return std::nullopt; }
};

/// @brief How a recording is replayed.
struct ReplayOptions {
  /// Real-time: each frame is delivered when its recorded time comes (scaled by `speed`) and stamped
  /// with the host clock at that moment, like a live camera — a slow consumer loses frames.
  /// Deterministic (false): every frame, at the consumer's pace (the sink may block): the same run
  /// gives the same results.
  bool realtime = false;
  double speed = 1.0;  ///< real-time only: 2 plays twice as fast
  bool loop = false;   ///< start over at the end, timestamps continuing
  /// Decode every frame once, up front, and deliver from memory: what is measured is then the
  /// pipeline, not PNG decoding (benchmarks).
  bool preload = false;
  /// Frame buffers. Real time: enough for a full capture queue and a synchronizer holding its most
  /// of every camera (24 + 3 × 5 with LiveTracker's defaults); a frame finding none free is lost, as a
  /// live camera's would be. Deterministic: the source waits for a free one (a synchronizer holds at
  /// most 3 × 17 with the Python binding's deterministic queue, fewer than 64: buffers come back).
  std::size_t pool_buffers = 64;
};

/// @brief Replays the headset cameras of a recording (docs/recording-format.md) in timestamp order.
/// device_ns is the recorded timestamp (shifted by the loop's length on each loop), what frames are
/// synchronized on; host_ns is the host clock when the frame was delivered, what latency counts from.
class ReplaySource : public FrameSource {
 public:
  ReplaySource(const std::filesystem::path& recording, const ReplayOptions& options = {});
  ~ReplaySource() override;
  std::vector<SourceCamera> cameras() const override;
  void start(FrameSink sink) override;
  void stop() override;
  bool finished() const override;
  SourceStats stats() const override;
  /// The recording's neutral hold (its first pass; a loop's later passes are stamped after it).
  std::optional<Timestamp> neutral_hold_end() const override;
  /// The recording replayed, as its reader read it (its description and cameras).
  const RecordingReader& recording() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// @brief Frames pushed by the integrator's own camera code (C++ here; Python through the bindings).
/// push() copies into a pooled buffer; push_lent() takes memory the caller keeps alive until the
/// release callback runs (zero-copy, in a pooled record). Neither allocates.
class PushSource : public FrameSource {
 public:
  /// @param cameras  what will be pushed; push() refuses other roles, sizes or formats.
  /// @param pool_buffers  buffers (and lent-frame records): more than a full capture queue and a
  ///        synchronizer holding its most of every camera (24 + 3 × 5 with LiveTracker's defaults), so
  ///        that a push() blocked by the queue's back-pressure never finds the pool empty.
  explicit PushSource(std::vector<SourceCamera> cameras, std::size_t pool_buffers = 64);
  ~PushSource() override;
  std::vector<SourceCamera> cameras() const override;
  void start(FrameSink sink) override;
  void stop() override;
  /// After end_of_stream(), once every push that had begun has delivered its frame: LiveTracker then
  /// flushes the synchronizer, delivers what is left and reports finished().
  bool finished() const override;
  SourceStats stats() const override;

  /// Copies one frame in and delivers it on the calling thread: `frame` describes the caller's image (its role,
  /// width, height and format those the camera was declared with, rows of `stride` bytes at `data`) and its
  /// capture times; host_ns 0 means "now" (CLOCK_MONOTONIC), its sequence is the source's. Throws Error for a
  /// frame that is not the declared camera's. Returns false when it was not delivered: not started, after
  /// end_of_stream(), or no free buffer (counted).
  bool push(const Frame& frame);
  /// Delivers memory the caller owns, described and checked as for push(); `release(context)` runs when the
  /// pipeline lets go of it (at once when it is not delivered or is refused).
  bool push_lent(const Frame& frame, void (*release)(void*), void* context);
  /// No more frames will come (the cameras closed, the recording being pushed has ended): later pushes are
  /// not delivered, and the source is finished once the pushes running now have returned (GStreamer's appsrc
  /// end-of-stream). Any thread.
  void end_of_stream();

 private:
  /// Counts a push as running, unless the source is stopped or its stream has ended (false: it must not
  /// deliver).
  bool begin_push();
  const SourceCamera& camera(CameraRole role) const;
  /// Throws Error, `what` first, unless `frame` is an image of its role's declared camera.
  void check(const Frame& frame, const char* what) const;
  std::vector<SourceCamera> cameras_;
  FramePool pool_;
  FramePool lent_;  ///< records for push_lent(): as many as pool_ has buffers
  FrameSink sink_;
  std::atomic<bool> running_{false};
  std::atomic<std::uint64_t> delivered_{0};
  std::atomic<std::uint64_t> sequence_{0};
  std::atomic<bool> ended_{false};
  std::atomic<int> pushing_{0};  ///< pushes between begin_push() and their return
};

/// The host monotonic clock (CLOCK_MONOTONIC, the clock V4L2 timestamps frames with), in ns.
Timestamp monotonic_now();

}  // namespace hmdtrack

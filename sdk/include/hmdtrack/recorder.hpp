// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Recording a frame source — live cameras, pushed frames, a replay — into a recording
/// (docs/recording-format.md) that the replay source and the trackers read back: the fixtures of
/// hardware-in-the-loop tests (`hmdtrack record`).
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <vector>

#include "hmdtrack/headset_calibration.hpp"
#include "hmdtrack/recording.hpp"
#include "hmdtrack/source.hpp"

namespace hmdtrack {

struct RecorderOptions {
  /// Frames copied out of the source and waiting to be written, all cameras together. A live camera's frame
  /// finding none free is lost and counted (`RecorderStats::dropped`); the source's own buffers go back at once.
  std::size_t buffers = 256;
  /// Wait for a free buffer instead of dropping: every frame is written; the source is held back meanwhile. A
  /// deterministic ReplaySource should be recorded so (the Python binding and `hmdtrack record` do), pushed frames
  /// may be; live cameras should not wait.
  bool lossless = false;
  /// The session opens with the wearer's face at rest for this long from the first frame: written as the
  /// recording's neutral hold (metadata `neutral_hold_end_ns`), the reference of a model that has one. With
  /// none, a source's own hold (a replayed recording's) is kept.
  std::optional<std::chrono::nanoseconds> neutral_hold;
  /// Each camera's intrinsics, distortion and pose (T_BS = T_head_cam) in sensor.yaml, from a headset
  /// calibration; without one sensor.yaml says only role, size, format and rate.
  std::optional<HeadsetCalibration> calibration;
};

struct RecorderStats {
  std::uint64_t frames_in = 0;     ///< frames the source delivered
  std::uint64_t written = 0;       ///< frames in the recording
  std::uint64_t dropped = 0;       ///< lost for want of a free buffer (not lossless), or let go once the recording failed
  std::uint64_t out_of_order = 0;  ///< negative or not after their camera's previous frame: not written (data.csv increases)
  std::vector<std::uint64_t> written_by_camera;  ///< in the source's camera order
};

/// @brief Writes every frame of `source` into a new recording at `out`, one writer thread a camera (a PNG of a
/// 400×400 IR frame takes ~4 ms to encode: one thread would not keep up with three cameras at 90 Hz), each
/// frame under its capture timestamp (`device_ns`). The recording is complete — hmdtrack.yaml written last —
/// once stop() has returned; a recording whose writer died half-way has no hmdtrack.yaml and is refused.
class Recorder {
 public:
  /// Refuses an `out` that already holds a recording (the writer's rule), a source with a rig camera or two
  /// cameras of one role, and a calibration of other image sizes; a refusal leaves `out` as it was.
  Recorder(std::unique_ptr<FrameSource> source, const std::filesystem::path& out, RecordingInfo info,
           RecorderOptions options = {});
  ~Recorder();  ///< stop(), its errors swallowed
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;

  /// Starts the writers and the source. When the source cannot start (a camera refuses to stream), nothing is
  /// left behind: the folder is as it was before the Recorder was made.
  void start();
  /// Stops the source, writes every frame taken, and closes the recording. Throws what made the recording fail
  /// — a writer's error (a full disk), the source's own (a replayed recording's unreadable image), a frame the
  /// source did not declare — if something did: the recording is then left without hmdtrack.yaml, which the
  /// reader refuses as incomplete.
  void stop();
  /// Stops as stop() does but keeps nothing: no hmdtrack.yaml (the capture went wrong outside the Recorder, an
  /// OAK feeder's error say). Throws nothing.
  void abandon();
  /// The source has finished (a replay's last frame, a push source's end of stream) and every frame taken is
  /// written; stop() still closes the recording. Throws what made the recording fail, once it has (as
  /// LiveTracker::finished() does), so that a live recording does not go on unwritten.
  bool finished() const;
  /// Whether the recording has failed (finished() and stop() throw why).
  bool failed() const;
  /// Waits until finished() or `timeout`; true when finished. Throws as finished() does.
  bool wait(std::chrono::nanoseconds timeout) const;
  RecorderStats stats() const;
  /// The source, to push frames into a PushSource.
  FrameSource& source();
  const std::filesystem::path& path() const;

 private:
  void finish(bool keep);
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hmdtrack

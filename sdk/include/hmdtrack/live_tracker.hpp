// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief The real-time tracker: a capture source's frames → bounded queue → sync into headset frames
/// → preprocessing into the encoder's input tensors → ONNX Runtime → z = A mu_y + b → results by
/// polling, callback and sinks (CSV, OSC). Allocation-free per frame after start().
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>

#include "hmdtrack/encoder.hpp"
#include "hmdtrack/preprocess.hpp"
#include "hmdtrack/queue.hpp"
#include "hmdtrack/source.hpp"
#include "hmdtrack/sync.hpp"

namespace hmdtrack {

/// @brief One z, modelled on OpenXR face tracking (XrFaceExpressionWeights: sampleTime, isValid,
/// confidences).
struct LiveResult {
  static constexpr int kMaxCode = 512;  ///< largest y or z a package may have for the live tracker

  std::uint64_t sequence = 0;      ///< results produced so far, from 0 (gaps in what a poller sees = drops)
  Timestamp timestamp = 0;         ///< capture time of H_t: its mouth frame's device timestamp
  Timestamp host_capture_ns = 0;   ///< host clock at the mouth frame's capture
  Timestamp host_done_ns = 0;      ///< host clock when z was ready
  std::int64_t latency_ns = 0;     ///< host_done_ns − host_capture_ns: capture → z
  std::array<Timestamp, 3> frame_timestamps{};    ///< device timestamp per role
  std::array<std::uint64_t, 3> frame_sequence{};  ///< source sequence number per role
  std::array<std::int64_t, 3> skew_ns{};          ///< per role, relative to `timestamp`
  /// Stage timings of this result, ns: sync (frame arrival of the set's last frame until matched),
  /// preprocessing, encoder, regressor.
  std::int64_t sync_ns = 0, preprocess_ns = 0, encode_ns = 0, regress_ns = 0;
  /// exp(−mean_i σ_i²) over y's dimensions, σ = exp(log σ_y): 1 when the encoder is sure, e⁻¹ ≈ 0.37
  /// when its posterior is as wide as the prior N(0, I) (docs/tracker.md).
  float confidence = 0.0f;
  /// Everything finite, confidence at least the tracker's min_confidence.
  bool is_valid = false;
  /// Encoded as a frame of the wearer's neutral hold (set_neutral_hold, hold_neutral_for, or the replayed
  /// recording's): the session reference of a package that has one. The first result without it after a
  /// hold's says the hold is over (an integrator's cue to end its calibration prompt).
  bool neutral_hold = false;
  int y_dim = 0;
  int z_dim = 0;
  std::array<float, kMaxCode> z{};
  std::array<float, kMaxCode> y{};          ///< mu_y
  std::array<float, kMaxCode> log_sigma{};  ///< log sigma_y
};

/// @brief Where every frame that did not become part of a result went.
struct LiveStats {
  std::uint64_t frames_in = 0;       ///< frames the pipeline took from the capture queue
  std::uint64_t results = 0;
  std::uint64_t capture_dropped = 0; ///< dropped by the capture queue's policy (the pipeline fell behind)
  std::uint64_t results_dropped = 0; ///< results no poller took before the result queue overflowed
  std::uint64_t encode_ns = 0;       ///< total encoder time of the results (warm-up not counted)
  SyncStats sync;                    ///< unmatched, out of order, left at the end, per role
  SourceStats source;                ///< pool exhaustion, late frames
};

/// @brief Receives every result on the pipeline thread (after the callback).
class ResultSink {
 public:
  virtual ~ResultSink() = default;
  virtual void write(const LiveResult& result) = 0;
};

/// @brief `#timestamp [ns],z0,...` rows — the recording format's ground-truth table, so a z.csv can be
/// compared with groundtruth/z.csv directly.
class CsvSink : public ResultSink {
 public:
  explicit CsvSink(const std::filesystem::path& path);
  ~CsvSink() override;
  void write(const LiveResult& result) override;

 private:
  std::FILE* file_ = nullptr;
  bool header_ = false;
};

/// @brief z as OSC 1.0 messages over UDP, one datagram each (docs/tracker.md):
/// `PREFIX/z` with type tags `,h` + `f`×z_dim (timestamp ns as int64, then z), and `PREFIX/status`
/// with `,hfif` (timestamp, confidence, is_valid, latency in ms). Never blocks: a datagram the
/// socket cannot take is counted as dropped.
class OscSender : public ResultSink {
 public:
  OscSender(const std::string& host, int port, std::string prefix = "/hmdtrack");
  ~OscSender() override;
  void write(const LiveResult& result) override;
  std::uint64_t sent() const { return sent_; }
  std::uint64_t dropped() const { return dropped_; }

 private:
  int socket_ = -1;
  std::array<std::uint8_t, 16> address_{};  // sockaddr_in, kept opaque here
  std::string prefix_;
  std::vector<std::uint8_t> buffer_;        // sized once for the largest message
  std::uint64_t sent_ = 0, dropped_ = 0;
};

/// LiveTrackerOptions::inference_cpu: the last CPU the starting thread may run on, when ONNX Runtime
/// runs on one thread and another CPU is left for the rest; otherwise wherever the OS puts it.
inline constexpr int kAutoCpu = -2;
/// LiveTrackerOptions::inference_cpu: no pinning, the OS places every thread.
inline constexpr int kAnyCpu = -1;

struct LiveTrackerOptions {
  EncoderOptions encoder;
  /// The CPU the inference thread runs on, alone among the tracker's threads: the pipeline thread
  /// and the threads the source starts in start() run on the other CPUs the starting thread may use
  /// (Linux; elsewhere nothing is pinned). Threads of the caller's — a camera HAL pushing frames, a
  /// Python callback's dispatcher — keep their own; with kAutoCpu every tracker of a process picks
  /// the same, last CPU. A core of its own keeps ONNX Runtime's working set in that core's caches:
  /// left to the OS, the tracker's other threads visit it and the encoder ran 10-20 % slower
  /// (docs/performance.md). kAutoCpu, kAnyCpu, or a CPU number (start() refuses one the starting
  /// thread may not use). ONNX Runtime's own intra-op threads, if more than one, are not pinned.
  int inference_cpu = kAutoCpu;
  std::map<CameraRole, CropBox> crops;   ///< per role; the whole image when absent
  /// Live: the capture queue drops its oldest frame when the pipeline falls behind (never stalls the
  /// camera). Deterministic: it blocks the source, so nothing is dropped.
  DropPolicy capture_policy = DropPolicy::drop_oldest;
  /// Frames of all cameras together: 24 is eight per headset camera, 89 ms at 90 Hz, so a stall of the
  /// process shorter than that (a shared machine's, a page fault's) delays frames instead of losing
  /// them, and a longer one drops the oldest. The backlog clears fast when the encoder runs in a
  /// fraction of the frame period; with one that takes most of it, a smaller queue keeps latency down.
  std::size_t capture_queue = 24;
  std::size_t result_queue = 64;        ///< results kept for next() (oldest dropped when full)
  std::size_t sync_queue = 4;           ///< frames per role the synchronizer holds while waiting
  float min_confidence = 0.05f;
};

/// @brief Threads: the source's own (capture); the pipeline thread (sync, preprocessing into one of two
/// encoder slots, and delivery: regressor, result, callback, sinks); the inference thread (the encoder
/// alone), which runs set t while the pipeline thread preprocesses set t+1. stop() is two-phase: the
/// source stops and the queues close, the threads are joined; only then is anything freed.
class LiveTracker {
 public:
  LiveTracker(std::unique_ptr<FrameSource> source, const std::filesystem::path& model,
              const LiveTrackerOptions& options = {});
  ~LiveTracker();
  LiveTracker(const LiveTracker&) = delete;
  LiveTracker& operator=(const LiveTracker&) = delete;

  /// Called with every result on the pipeline thread; set before start() (after it: Error). Keep it short:
  /// the next set's preprocessing waits for it, and the encoder once that set is late (from Python,
  /// `on_result` takes results on a thread of its own). It must not stop or destroy its tracker: stop()
  /// from the pipeline thread throws Error, and the destructor there aborts the process with a message
  /// (neither can wait for the thread it runs on); stop it from another thread.
  void on_result(std::function<void(const LiveResult&)> callback);
  /// Adds a sink (kept alive by the tracker); before start() (after it: Error). As the callback, it runs on
  /// the pipeline thread and must not stop or destroy its tracker.
  void add_sink(std::shared_ptr<ResultSink> sink);

  /// Starts the source and the threads. Once: a second start(), or one after stop(), throws Error.
  void start();
  /// Stops the source and joins the threads (results already made stay for next()); any thread but the
  /// pipeline's (there: Error). Idempotent.
  void stop();
  /// The source has finished and every frame has gone through (results may still wait in next()).
  bool finished() const;
  /// The next result in order; false after `timeout`, or when finished and none is left. A poller
  /// that stops on finished() calls next() once more after seeing it: a last result may have come
  /// between a next() that timed out and finished().
  bool next(LiveResult& out, std::chrono::nanoseconds timeout);
  /// The newest result so far; false before the first.
  bool latest(LiveResult& out) const;
  LiveStats stats() const;
  /// Starts a new session of a session-normalized encoder (docs/model-package.md): the set encoded next
  /// is standardized with no earlier frames' statistics — call it when the headset is put on, or given
  /// to another wearer. Any thread, any time; nothing for other encoders.
  void reset_session();
  /// Marks the sets staged from now on as the wearer's neutral hold (true: during the integrator's
  /// calibration prompt, "relax your face and look straight ahead") or not (false): a package with a session
  /// reference centres its referenced cameras on the hold's mean (Encoder::set_neutral_hold). A set already
  /// staged when it is called (at most two) is encoded as before. A replay source's recording marks its own
  /// hold (FrameSource::neutral_hold_end) beside this. Any thread, any time.
  void set_neutral_hold(bool holding);
  /// A neutral hold of `duration` in capture time: the set staged next and every set stamped less than
  /// `duration` after it are the hold's. The clock is the frames' own, so the hold spans the same frames
  /// however late the pipeline runs; results say which (LiveResult::neutral_hold). set_neutral_hold(false)
  /// ends it early. A call after a hold has ended starts a new hold (its frames replace the reference); one
  /// made during a hold moves that hold's end, its frames joining the same reference. Any thread, any time;
  /// throws for a duration ≤ 0.
  void hold_neutral_for(std::chrono::nanoseconds duration);
  /// The CPU the inference thread was pinned to by start(), or kAnyCpu.
  int inference_cpu() const;
  const ModelManifest& manifest() const;
  FrameSource& source();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hmdtrack

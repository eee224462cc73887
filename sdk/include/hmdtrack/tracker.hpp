// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief The walking skeleton of the pipeline: deterministic replay of a recording → sync into
/// headset frames → preprocess → encoder → regressor → results with timestamps.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <vector>

#include "hmdtrack/encoder.hpp"
#include "hmdtrack/preprocess.hpp"
#include "hmdtrack/sync.hpp"

namespace hmdtrack {

/// @brief One output of the tracker: the avatar code z for one headset frame H_t.
struct TrackResult {
  Timestamp timestamp = 0;                  ///< of the headset frame (its mouth frame)
  std::array<Timestamp, 3> frame_timestamps{};  ///< per role
  std::array<std::int64_t, 3> skew_ns{};     ///< per role, relative to `timestamp`
  std::array<std::uint64_t, 3> frame_index{};  ///< row of each camera's data.csv
  bool neutral_hold = false;  ///< of the recording's neutral hold (stamped before its neutral_hold_end_ns)
  std::vector<float> z;
  std::vector<float> y;          ///< mu_y
  std::vector<float> log_sigma;  ///< log sigma_y
};

/// @brief Counters of a run.
struct TrackerStats {
  std::uint64_t frames_in = 0;  ///< camera frames read
  std::uint64_t results = 0;    ///< headset frames encoded
  SyncStats sync;
  double encode_seconds = 0.0;  ///< time inside the encoder
  double total_seconds = 0.0;   ///< wall time from the first next() call to the latest return
};

/// @brief Options of a tracker.
struct TrackerOptions {
  EncoderOptions encoder;
  /// Crop per role; the whole image when absent (the headset calibration file's boxes, later).
  std::map<CameraRole, CropBox> crops;
};

/// @brief Deterministic replay: HeadsetFrameReader (every frame read in timestamp order at the
/// consumer's pace, none dropped by the source, the synchronizer dropping and counting only frames
/// without partners) → encoder → regressor.
class Tracker {
 public:
  Tracker(const std::filesystem::path& recording, const std::filesystem::path& model,
          const TrackerOptions& options = {});
  ~Tracker();
  Tracker(const Tracker&) = delete;
  Tracker& operator=(const Tracker&) = delete;

  /// Fills `out` with the next result; false at the end of the recording.
  bool next(TrackResult& out);
  const TrackerStats& stats() const;
  const ModelManifest& manifest() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hmdtrack

// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Deterministic replay of a recording as headset frames H_t, preprocessed for an encoder:
/// the part of the pipeline before inference, shared by the tracker and by training and debugging
/// tools, so that they all see exactly the tensors the runtime feeds the encoder.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>

#include "hmdtrack/model_package.hpp"
#include "hmdtrack/preprocess.hpp"
#include "hmdtrack/recording.hpp"
#include "hmdtrack/sync.hpp"

namespace hmdtrack {

/// @brief Every frame of the recording's three headset cameras is read in timestamp order (none is
/// dropped by the source); the synchronizer groups them into headset frames, dropping and counting
/// only frames without partners; each matched set is decoded and preprocessed as `inputs` say.
class HeadsetFrameReader {
 public:
  /// @param inputs  the encoder inputs (sizes, normalization), one per role, ordered by role
  /// @param crops   per role; the whole image when absent
  HeadsetFrameReader(const std::filesystem::path& recording, const std::vector<ModelInput>& inputs,
                     const std::map<CameraRole, CropBox>& crops = {});
  ~HeadsetFrameReader();
  HeadsetFrameReader(const HeadsetFrameReader&) = delete;
  HeadsetFrameReader& operator=(const HeadsetFrameReader&) = delete;

  /// The next headset frame: writes each role's input tensor (height × width floats) to `out[role]`
  /// and returns its set; false at the end of the recording.
  bool next(SyncedSet& set, const std::array<float*, 3>& out);

  const RecordingReader& recording() const;
  /// The encoder inputs this reader prepares, ordered by role.
  const std::vector<ModelInput>& inputs() const;
  const SyncStats& sync_stats() const;
  /// Camera frames read so far.
  std::uint64_t frames_in() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hmdtrack

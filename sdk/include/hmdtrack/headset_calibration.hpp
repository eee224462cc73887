// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief The headset calibration file (ARCHITECTURE.md's contract; docs/calibration.md): written by
/// `hmdtrack calibrate extrinsics`, read here for each camera's crop box, intrinsics and pose.
#pragma once

#include <array>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "hmdtrack/preprocess.hpp"
#include "hmdtrack/types.hpp"

namespace hmdtrack {

/// @brief One headset camera of a calibration file.
struct CameraCalibration {
  CameraRole role = CameraRole::mouth;
  int width = 0;
  int height = 0;
  std::array<double, 4> intrinsics{};  ///< fx, fy, cx, cy (pixels)
  std::vector<double> distortion;      ///< radial-tangential k1, k2, p1, p2[, k3]
  std::array<double, 16> T_head_cam{};  ///< 4x4 row-major, metres
  CropBox crop;                        ///< the encoder's box, with its rotation and flip
};

struct HeadsetCalibration {
  std::string headset_id;
  std::string method;
  std::map<CameraRole, CameraCalibration> cameras;

  /// Reads and validates a file; errors name the file and the field.
  static HeadsetCalibration load(const std::filesystem::path& path);
  /// The crop boxes, for TrackerOptions / LiveTrackerOptions.
  std::map<CameraRole, CropBox> crops() const;
};

}  // namespace hmdtrack

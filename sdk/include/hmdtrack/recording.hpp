// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Recordings in the EuRoC/ASL layout plus hmdtrack.yaml and groundtruth/
/// (docs/recording-format.md). The one reader and the one writer of the project.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hmdtrack/image.hpp"
#include "hmdtrack/types.hpp"

namespace hmdtrack {

/// @brief What `mav0/camN/sensor.yaml` says about one camera.
struct CameraInfo {
  std::string name;  ///< folder name under mav0/, e.g. "cam0"
  CameraRole role = CameraRole::mouth;
  int width = 0;
  int height = 0;
  PixelFormat format = PixelFormat::gray8;
  double rate_hz = 0.0;
  std::string camera_model = "pinhole";
  std::array<double, 4> intrinsics{};  ///< fu, fv, cu, cv (pixels)
  std::string distortion_model = "radial-tangential";
  std::vector<double> distortion;      ///< k1, k2, p1, p2 for radial-tangential
  std::array<double, 16> T_BS{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};  ///< row-major, body←sensor
};

/// @brief What `hmdtrack.yaml` says about the whole recording.
struct RecordingInfo {
  int format_version = 1;
  std::string domain = "real";  ///< "real" or "synthetic" (paper §5.1: H^R or H^S)
  std::string headset_id;
  /// Files present under groundtruth/: tables NAME.csv and transform sets NAME.yaml, e.g. "z.csv".
  std::vector<std::string> groundtruth;
  /// Free-form provenance (simulator seed, identity, tool versions), kept as strings.
  std::map<std::string, std::string> metadata;
};

/// @brief One row of a camera's data.csv.
struct FrameEntry {
  Timestamp timestamp = 0;
  std::string filename;
};

/// @brief A numeric table from groundtruth/NAME.csv: a timestamp column and named value columns.
struct GroundTruthTable {
  std::vector<std::string> columns;  ///< value columns (without the timestamp)
  std::vector<Timestamp> timestamps;
  std::vector<double> values;  ///< row-major, timestamps.size() × columns.size()
};

/// @brief Named rigid transforms from groundtruth/NAME.yaml, e.g. T_head_cam per camera role:
/// 4x4 row-major, metres, T_A_B maps points from frame B to frame A.
using TransformSet = std::map<std::string, std::array<double, 16>>;

/// @brief Reads and validates a recording. Opening checks hmdtrack.yaml, every sensor.yaml and
/// data.csv (rows, strictly increasing timestamps, each image file present); images are decoded and
/// checked against sensor.yaml when read. Every error names the file, the line or field, and what
/// was expected.
class RecordingReader {
 public:
  explicit RecordingReader(const std::filesystem::path& root);

  const std::filesystem::path& root() const { return root_; }
  const RecordingInfo& info() const { return info_; }
  /// Cameras in folder order (cam0, cam1, ...).
  const std::vector<CameraInfo>& cameras() const { return cameras_; }
  const std::vector<FrameEntry>& frames(std::size_t camera) const;
  /// Index of the camera with this headset role (the first rig camera for `rig`); throws if none.
  std::size_t camera_for_role(CameraRole role) const;

  /// Decodes frame `index` of `camera` into `out` (reallocating only if its size differs).
  void read_image(std::size_t camera, std::size_t index, Image& out) const;
  /// Path of the image file of frame `index` of `camera`.
  std::filesystem::path image_path(std::size_t camera, std::size_t index) const;

  /// Whether groundtruth/FILE is listed, e.g. has_groundtruth("z.csv").
  bool has_groundtruth(const std::string& file) const;
  /// groundtruth/NAME.csv.
  GroundTruthTable read_groundtruth(const std::string& name) const;
  /// groundtruth/NAME.yaml.
  TransformSet read_transforms(const std::string& name) const;

 private:
  std::filesystem::path root_;
  RecordingInfo info_;
  std::vector<CameraInfo> cameras_;
  std::vector<std::vector<FrameEntry>> frames_;
};

/// The instant before which the recording's session holds the wearer's face at rest (metadata
/// `neutral_hold_end_ns`, docs/recording-format.md): its headset frames stamped earlier are the session's
/// neutral hold, the reference of a model with a session reference. None without one; a value that is not
/// an integer is an error naming the file and the key.
std::optional<Timestamp> neutral_hold_end(const RecordingReader& reader);

/// @brief Writes a recording. Cameras are declared first, then frames are appended in increasing
/// timestamp order per camera; `close()` (or the destructor) finishes data.csv files and writes hmdtrack.yaml.
/// A writer destroyed by an exception abandons the recording instead (no hmdtrack.yaml: it is refused as
/// incomplete). Refuses to write into a folder that already holds a recording.
class RecordingWriter {
 public:
  RecordingWriter(const std::filesystem::path& root, RecordingInfo info);
  ~RecordingWriter();
  RecordingWriter(const RecordingWriter&) = delete;
  RecordingWriter& operator=(const RecordingWriter&) = delete;

  /// Declares a camera; its name is chosen as camN. Returns its index.
  std::size_t add_camera(CameraInfo camera);
  /// Writes one frame as a PNG; the image must match the camera's size and format. Calls for different
  /// cameras may run at once (on threads of their own; the Recorder writes so).
  void write_frame(std::size_t camera, Timestamp timestamp, const ImageView& image);
  /// Whether write_frame would take a frame of `camera` at `timestamp`: not negative and after the camera's
  /// previous frame (data.csv increases). Safe beside writes of other cameras.
  bool follows(std::size_t camera, Timestamp timestamp) const;
  /// Sets (or replaces) one metadata entry of hmdtrack.yaml, which close() writes.
  void set_metadata(const std::string& key, const std::string& value);
  /// Writes groundtruth/NAME.csv and lists it in hmdtrack.yaml.
  void write_groundtruth(const std::string& name, const GroundTruthTable& table);
  /// Writes groundtruth/NAME.yaml and lists it in hmdtrack.yaml.
  void write_transforms(const std::string& name, const TransformSet& transforms);
  /// Flushes everything; further writes throw.
  void close();
  /// Gives the recording up: closes its files without writing hmdtrack.yaml, so that it is refused as
  /// incomplete (a writer that failed half-way). Further writes throw; close() does nothing.
  void abandon();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hmdtrack

// SPDX-License-Identifier: Apache-2.0
// Names of the recording layout (docs/recording-format.md), shared by the reader and the writer.
#pragma once

namespace hmdtrack::detail {

inline constexpr const char* kRecordingFile = "hmdtrack.yaml";
inline constexpr const char* kBodyFolder = "mav0";
inline constexpr const char* kSensorFile = "sensor.yaml";
inline constexpr const char* kDataCsv = "data.csv";
inline constexpr const char* kDataFolder = "data";
inline constexpr const char* kGroundTruthFolder = "groundtruth";
inline constexpr const char* kDataCsvHeader = "#timestamp [ns],filename";
inline constexpr int kRecordingFormatVersion = 1;
inline constexpr int kMaxImageSide = 16384;

}  // namespace hmdtrack::detail

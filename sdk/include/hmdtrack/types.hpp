// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Vocabulary shared by every part: camera roles, pixel formats, timestamps.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace hmdtrack {

/// @brief Nanoseconds on one monotonic clock (ARCHITECTURE.md, "Time").
using Timestamp = std::int64_t;

/// @brief What a camera of a recording is: a headset camera and the part of the face it sees (paper
/// §5.1: H_t^m, H_t^l, H_t^r), or a camera of the multi-camera capture rig (calibration sessions).
enum class CameraRole : std::uint8_t { mouth = 0, eye_left = 1, eye_right = 2, rig = 3 };

/// @brief The headset roles, in the order the encoder's branches take them.
inline constexpr std::array<CameraRole, 3> kHeadsetRoles = {CameraRole::mouth, CameraRole::eye_left,
                                                            CameraRole::eye_right};

/// @brief "mouth", "eye_left", "eye_right".
std::string_view to_string(CameraRole role);
/// @brief Inverse of to_string; empty for an unknown name.
std::optional<CameraRole> role_from_string(std::string_view name);

/// @brief Pixel layout of a camera image. GRAY8 and GRAY16 are what IR cameras give (and all a
/// recording holds); YUYV is what many UVC cameras stream, its Y bytes being the gray image.
enum class PixelFormat : std::uint8_t { gray8 = 0, gray16 = 1, yuyv = 2 };

std::string_view to_string(PixelFormat format);
std::optional<PixelFormat> pixel_format_from_string(std::string_view name);
/// @brief Bytes per pixel (YUYV: 2, its Y and alternating U/V bytes).
int bytes_per_pixel(PixelFormat format);

}  // namespace hmdtrack

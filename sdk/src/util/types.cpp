// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/image.hpp"
#include "hmdtrack/queue.hpp"
#include "hmdtrack/types.hpp"
#include "hmdtrack/version.hpp"

namespace hmdtrack {

std::string_view to_string(CameraRole role) {
  switch (role) {
    case CameraRole::mouth: return "mouth";
    case CameraRole::eye_left: return "eye_left";
    case CameraRole::eye_right: return "eye_right";
    case CameraRole::rig: return "rig";
  }
  return "unknown";
}

std::optional<CameraRole> role_from_string(std::string_view name) {
  for (CameraRole role : kHeadsetRoles) {
    if (to_string(role) == name) return role;
  }
  if (name == "rig") return CameraRole::rig;
  return std::nullopt;
}

std::string_view to_string(PixelFormat format) {
  switch (format) {
    case PixelFormat::gray8: return "gray8";
    case PixelFormat::gray16: return "gray16";
    case PixelFormat::yuyv: return "yuyv";
  }
  return "unknown";
}

std::optional<PixelFormat> pixel_format_from_string(std::string_view name) {
  if (name == "gray8") return PixelFormat::gray8;
  if (name == "gray16") return PixelFormat::gray16;
  if (name == "yuyv") return PixelFormat::yuyv;
  return std::nullopt;
}

int bytes_per_pixel(PixelFormat format) { return format == PixelFormat::gray8 ? 1 : 2; }

void Image::reset(int width, int height, PixelFormat format) {
  width_ = width;
  height_ = height;
  format_ = format;
  pixels_.resize(static_cast<std::size_t>(width) * static_cast<std::size_t>(height) *
                 static_cast<std::size_t>(bytes_per_pixel(format)));
}

const char* to_string(DropPolicy policy) {
  switch (policy) {
    case DropPolicy::block: return "block";
    case DropPolicy::drop_oldest: return "drop_oldest";
    case DropPolicy::keep_latest: return "keep_latest";
  }
  return "unknown";
}

std::string version() { return HMDTRACK_VERSION; }

}  // namespace hmdtrack

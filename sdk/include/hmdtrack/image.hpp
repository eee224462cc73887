// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Plain image buffers at the API boundary (no OpenCV types in public headers).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "hmdtrack/types.hpp"

namespace hmdtrack {

/// @brief A non-owning view of pixels: `height` rows of `stride` bytes each.
struct ImageView {
  const std::uint8_t* data = nullptr;
  int width = 0;
  int height = 0;
  std::ptrdiff_t stride = 0;  ///< bytes from one row to the next
  PixelFormat format = PixelFormat::gray8;
};

/// @brief An owning, tightly packed image.
class Image {
 public:
  Image() = default;
  Image(int width, int height, PixelFormat format) { reset(width, height, format); }

  /// Makes the image width × height of `format`; keeps the allocation when the size is unchanged.
  void reset(int width, int height, PixelFormat format);

  int width() const { return width_; }
  int height() const { return height_; }
  PixelFormat format() const { return format_; }
  std::ptrdiff_t stride() const { return static_cast<std::ptrdiff_t>(width_) * bytes_per_pixel(format_); }
  std::uint8_t* data() { return pixels_.data(); }
  const std::uint8_t* data() const { return pixels_.data(); }
  std::size_t size_bytes() const { return pixels_.size(); }
  ImageView view() const { return {pixels_.data(), width_, height_, stride(), format_}; }

 private:
  std::vector<std::uint8_t> pixels_;
  int width_ = 0;
  int height_ = 0;
  PixelFormat format_ = PixelFormat::gray8;
};

}  // namespace hmdtrack

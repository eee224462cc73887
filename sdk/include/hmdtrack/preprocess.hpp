// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Camera image → encoder input tensor: crop, resize, normalize, written in place.
#pragma once

#include <optional>
#include <vector>

#include "hmdtrack/image.hpp"
#include "hmdtrack/model_package.hpp"

namespace hmdtrack {

/// @brief Mirroring of a crop, applied after its rotation.
enum class Flip : std::uint8_t { none = 0, horizontal = 1, vertical = 2, both = 3 };

/// @brief A rectangle in source pixels, and how it is turned to become the encoder's input: rotated
/// counter-clockwise by a multiple of 90°, then mirrored (a camera mounted sideways or seen through a
/// mirror; the headset calibration file's `crop`).
struct CropBox {
  int x = 0;
  int y = 0;
  int width = 0;
  int height = 0;
  int rotation_deg = 0;  ///< 0, 90, 180 or 270
  Flip flip = Flip::none;
  /// The size of the images the box was made for (a headset calibration's resolution of its camera): a
  /// Preprocessor refuses a box made for other images than its camera's. 0: not said, any size it fits.
  int image_width = 0;
  int image_height = 0;
};

/// @brief Prepares one camera's images for one encoder input. All buffers are sized at
/// construction; run() allocates nothing.
///
/// The crop is resized to the input size in float with area averaging when shrinking (no aliasing of
/// sensor noise) and bilinear interpolation otherwise — the definitions of OpenCV's INTER_AREA and
/// INTER_LINEAR, as separable filters whose taps are worked out once here (OpenCV's resize allocates
/// its tables on every call): columns first, straight from the source's pixels, then rows; then
/// normalized as the manifest says (the same numbers as normalizing first: the taps add up to one).
class Preprocessor {
 public:
  /// @param crop  the box to take; the whole image when empty. Must lie inside the image, and be made for
  ///              images of its size where the box says (CropBox::image_width).
  Preprocessor(const ModelInput& input, int source_width, int source_height, PixelFormat source_format,
               std::optional<CropBox> crop = std::nullopt);

  /// Writes input.height × input.width floats (row-major) to `out`.
  void run(const ImageView& source, float* out);

  const CropBox& crop() const { return crop_; }
  int output_width() const { return out_width_; }
  int output_height() const { return out_height_; }

 private:
  CropBox crop_;
  int source_width_;
  int source_height_;
  PixelFormat source_format_;
  int out_width_;
  int out_height_;
  double alpha_;  // x = alpha * p + beta
  double beta_;
  std::vector<std::uint8_t> luma_;  // YUYV sources: the crop's Y plane
  /// One axis of the resampling: output i = Σ weight[k] · input[index[k]], k in [start[i], start[i+1]).
  struct Taps {
    std::vector<int> start, index;
    std::vector<float> weight;
  };
  Taps taps_x_, taps_y_;
  int resized_width_ = 0, resized_height_ = 0;  // the crop resized, before its rotation
  std::vector<float> resized_;                  // only for a rotated or flipped crop
  std::vector<int> permutation_;                // input pixel i = resized_[permutation_[i]]
  void permute(float* out) const;
  std::vector<float> columns_;  // after the vertical pass: output height × crop width, in pixel units
};

}  // namespace hmdtrack

// SPDX-License-Identifier: Apache-2.0
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "hmdtrack/error.hpp"
#include "hmdtrack/preprocess.hpp"

namespace hmdtrack {

Preprocessor::Preprocessor(const ModelInput& input, int source_width, int source_height, PixelFormat source_format,
                           std::optional<CropBox> crop)
    : source_width_(source_width),
      source_height_(source_height),
      source_format_(source_format),
      out_width_(input.width),
      out_height_(input.height) {
  crop_ = crop.value_or(CropBox{0, 0, source_width, source_height});
  if (crop_.width <= 0 || crop_.height <= 0 || crop_.x < 0 || crop_.y < 0 || crop_.x + crop_.width > source_width ||
      crop_.y + crop_.height > source_height) {
    throw Error("crop box of " + std::string(to_string(input.role)) + " (x=" + std::to_string(crop_.x) + ", y=" +
                std::to_string(crop_.y) + ", w=" + std::to_string(crop_.width) + ", h=" + std::to_string(crop_.height) +
                ") is not inside the " + std::to_string(source_width) + "x" + std::to_string(source_height) + " image");
  }
  if (input.width <= 0 || input.height <= 0) throw Error("encoder input '" + input.name + "' has no size");
  if (!(input.normalization.std > 0)) throw Error("encoder input '" + input.name + "': normalization std must be above 0");
  const double p_max = source_format == PixelFormat::gray16 ? 65535.0 : 255.0;
  alpha_ = 1.0 / (p_max * input.normalization.std);
  beta_ = -input.normalization.mean / input.normalization.std;
  scaled_.resize(static_cast<std::size_t>(crop_.width) * static_cast<std::size_t>(crop_.height));
}

void Preprocessor::run(const ImageView& source, float* out) {
  if (source.width != source_width_ || source.height != source_height_ || source.format != source_format_) {
    throw Error("preprocess: image is " + std::to_string(source.width) + "x" + std::to_string(source.height) + " " +
                std::string(to_string(source.format)) + ", this preprocessor was set up for " + std::to_string(source_width_) +
                "x" + std::to_string(source_height_) + " " + std::string(to_string(source_format_)));
  }
  const int type = source_format_ == PixelFormat::gray16 ? CV_16UC1 : CV_8UC1;
  const cv::Mat src(source.height, source.width, type, const_cast<std::uint8_t*>(source.data), static_cast<std::size_t>(source.stride));
  const cv::Mat roi = src(cv::Rect(crop_.x, crop_.y, crop_.width, crop_.height));
  cv::Mat tensor(out_height_, out_width_, CV_32FC1, out);
  if (crop_.width == out_width_ && crop_.height == out_height_) {
    roi.convertTo(tensor, CV_32F, alpha_, beta_);
    return;
  }
  // Normalize first, resize in float: no rounding to the source's integer type in between.
  // Headers over our own buffers: OpenCV writes into them and allocates nothing.
  cv::Mat scaled(crop_.height, crop_.width, CV_32FC1, scaled_.data());
  roi.convertTo(scaled, CV_32F, alpha_, beta_);
  const bool shrinking = crop_.width >= out_width_ && crop_.height >= out_height_;
  cv::resize(scaled, tensor, tensor.size(), 0, 0, shrinking ? cv::INTER_AREA : cv::INTER_LINEAR);
}

}  // namespace hmdtrack

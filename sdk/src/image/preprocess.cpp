// SPDX-License-Identifier: Apache-2.0
#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "hmdtrack/error.hpp"
#include "hmdtrack/preprocess.hpp"

namespace hmdtrack {

namespace {

/// Box filter of a shrink by in/out: output i averages the input over [i·s, (i+1)·s), s = in/out,
/// each input pixel weighted by its overlap (OpenCV's INTER_AREA).
void area_taps(int in, int out, std::vector<int>& start, std::vector<int>& index, std::vector<float>& weight) {
  const double scale = static_cast<double>(in) / out;
  for (int i = 0; i < out; ++i) {
    start.push_back(static_cast<int>(index.size()));
    const double a = i * scale, b = (i + 1) * scale;
    for (int k = static_cast<int>(std::floor(a)); k < std::min(in, static_cast<int>(std::ceil(b))); ++k) {
      const double overlap = std::min(b, k + 1.0) - std::max(a, static_cast<double>(k));
      if (overlap > 1e-9) {
        index.push_back(k);
        weight.push_back(static_cast<float>(overlap / scale));
      }
    }
  }
  start.push_back(static_cast<int>(index.size()));
}

/// Linear interpolation at pixel centres, (i + 0.5)·in/out − 0.5, edges replicated (OpenCV's INTER_LINEAR).
void linear_taps(int in, int out, std::vector<int>& start, std::vector<int>& index, std::vector<float>& weight) {
  const double scale = static_cast<double>(in) / out;
  for (int i = 0; i < out; ++i) {
    start.push_back(static_cast<int>(index.size()));
    const double src = (i + 0.5) * scale - 0.5;
    int x0 = static_cast<int>(std::floor(src));
    double f = src - x0;
    if (x0 < 0) x0 = 0, f = 0;
    if (x0 >= in - 1) x0 = in - 1, f = 0;
    index.push_back(x0);
    weight.push_back(static_cast<float>(1 - f));
    if (f > 0) {
      index.push_back(x0 + 1);
      weight.push_back(static_cast<float>(f));
    }
  }
  start.push_back(static_cast<int>(index.size()));
}

/// The vertical pass, straight from the source's pixels: out row y = Σ_k weight[k] · source row
/// index[k], over the whole crop width. Contiguous rows, so the compiler vectorizes the conversion
/// and the multiply-adds; done first, it leaves the horizontal pass (a gather) only the output rows.
template <typename Pixel>
void vertical_pass(const std::uint8_t* first_row, std::size_t stride, int width, int rows, const std::vector<int>& start,
                   const std::vector<int>& index, const std::vector<float>& weight, float* out) {
  for (int y = 0; y < rows; ++y) {
    float* dst = out + static_cast<std::size_t>(y) * static_cast<std::size_t>(width);
    for (int k = start[y]; k < start[y + 1]; ++k) {
      const auto* src = reinterpret_cast<const Pixel*>(first_row + static_cast<std::size_t>(index[k]) * stride);
      const float w = weight[k];
      if (k == start[y]) {
        for (int x = 0; x < width; ++x) dst[x] = w * static_cast<float>(src[x]);
      } else {
        for (int x = 0; x < width; ++x) dst[x] += w * static_cast<float>(src[x]);
      }
    }
  }
}

}  // namespace

Preprocessor::Preprocessor(const ModelInput& input, int source_width, int source_height, PixelFormat source_format,
                           std::optional<CropBox> crop)
    : source_width_(source_width),
      source_height_(source_height),
      source_format_(source_format),
      out_width_(input.width),
      out_height_(input.height) {
  crop_ = crop.value_or(CropBox{0, 0, source_width, source_height});
  if (crop_.image_width > 0 && (crop_.image_width != source_width || crop_.image_height != source_height)) {
    // A box made for other images can lie inside these and still take the wrong part of the face.
    throw Error("crop box of " + std::string(to_string(input.role)) + " was made for " + std::to_string(crop_.image_width) +
                "x" + std::to_string(crop_.image_height) + " images (the headset calibration's resolution of that "
                "camera), the camera's are " + std::to_string(source_width) + "x" + std::to_string(source_height) +
                ": calibrate the headset at the resolution its cameras run at");
  }
  if (crop_.width <= 0 || crop_.height <= 0 || crop_.x < 0 || crop_.y < 0 || crop_.x + crop_.width > source_width ||
      crop_.y + crop_.height > source_height) {
    throw Error("crop box of " + std::string(to_string(input.role)) + " (x=" + std::to_string(crop_.x) + ", y=" +
                std::to_string(crop_.y) + ", w=" + std::to_string(crop_.width) + ", h=" + std::to_string(crop_.height) +
                ") is not inside the " + std::to_string(source_width) + "x" + std::to_string(source_height) +
                " image (crop boxes are in the camera's pixels)");
  }
  if (crop_.rotation_deg != 0 && crop_.rotation_deg != 90 && crop_.rotation_deg != 180 && crop_.rotation_deg != 270) {
    throw Error("crop box of " + std::string(to_string(input.role)) + ": rotation " + std::to_string(crop_.rotation_deg) +
                "° is not supported (0, 90, 180 or 270)");
  }
  if (input.width <= 0 || input.height <= 0) throw Error("encoder input '" + input.name + "' has no size");
  if (!(input.normalization.std > 0)) throw Error("encoder input '" + input.name + "': normalization std must be above 0");
  const double p_max = source_format == PixelFormat::gray16 ? 65535.0 : 255.0;
  alpha_ = 1.0 / (p_max * input.normalization.std);
  beta_ = -input.normalization.mean / input.normalization.std;
  if (source_format == PixelFormat::yuyv) luma_.resize(static_cast<std::size_t>(crop_.width) * static_cast<std::size_t>(crop_.height));
  // A quarter turn swaps the sides: the crop is resized to (height × width) of the input, then turned.
  const bool quarter = crop_.rotation_deg == 90 || crop_.rotation_deg == 270;
  resized_width_ = quarter ? out_height_ : out_width_;
  resized_height_ = quarter ? out_width_ : out_height_;
  const bool shrinking = crop_.width >= resized_width_ && crop_.height >= resized_height_;
  auto taps = shrinking ? area_taps : linear_taps;
  taps(crop_.width, resized_width_, taps_x_.start, taps_x_.index, taps_x_.weight);
  taps(crop_.height, resized_height_, taps_y_.start, taps_y_.index, taps_y_.weight);
  columns_.resize(static_cast<std::size_t>(resized_height_) * static_cast<std::size_t>(crop_.width));
  if (crop_.rotation_deg != 0 || crop_.flip != Flip::none) {
    // Where each input pixel comes from in the resized crop: flip, then undo the rotation.
    const int W = out_width_, H = out_height_, rw = resized_width_, rh = resized_height_;
    resized_.resize(static_cast<std::size_t>(rw) * static_cast<std::size_t>(rh));
    permutation_.resize(static_cast<std::size_t>(W) * static_cast<std::size_t>(H));
    const bool fx = crop_.flip == Flip::horizontal || crop_.flip == Flip::both;
    const bool fy = crop_.flip == Flip::vertical || crop_.flip == Flip::both;
    for (int y = 0; y < H; ++y) {
      for (int x = 0; x < W; ++x) {
        const int u = fx ? W - 1 - x : x, v = fy ? H - 1 - y : y;  // in the rotated (unflipped) image
        int sx = u, sy = v;                                         // in the resized crop (counter-clockwise turns)
        if (crop_.rotation_deg == 90) sx = rw - 1 - v, sy = u;
        if (crop_.rotation_deg == 180) sx = rw - 1 - u, sy = rh - 1 - v;
        if (crop_.rotation_deg == 270) sx = v, sy = rh - 1 - u;
        permutation_[static_cast<std::size_t>(y) * W + x] = sy * rw + sx;
      }
    }
  }
}

void Preprocessor::run(const ImageView& source, float* out) {
  if (source.width != source_width_ || source.height != source_height_ || source.format != source_format_) {
    throw Error("preprocess: image is " + std::to_string(source.width) + "x" + std::to_string(source.height) + " " +
                std::string(to_string(source.format)) + ", this preprocessor was set up for " + std::to_string(source_width_) +
                "x" + std::to_string(source_height_) + " " + std::string(to_string(source_format_)));
  }
  const int type = source_format_ == PixelFormat::gray16 ? CV_16UC1 : source_format_ == PixelFormat::yuyv ? CV_8UC2 : CV_8UC1;
  const cv::Mat src(source.height, source.width, type, const_cast<std::uint8_t*>(source.data), static_cast<std::size_t>(source.stride));
  cv::Mat roi = src(cv::Rect(crop_.x, crop_.y, crop_.width, crop_.height));
  if (source_format_ == PixelFormat::yuyv) {
    // Y0 U Y1 V: every pixel's first byte is its luma, the gray image the encoder takes.
    cv::Mat luma(crop_.height, crop_.width, CV_8UC1, luma_.data());
    cv::extractChannel(roi, luma, 0);
    roi = luma;
  }
  const bool turned = !permutation_.empty();
  float* resized = turned ? resized_.data() : out;
  if (crop_.width == resized_width_ && crop_.height == resized_height_) {
    cv::Mat tensor(resized_height_, resized_width_, CV_32FC1, resized);
    roi.convertTo(tensor, CV_32F, alpha_, beta_);
    if (turned) permute(out);
    return;
  }
  // Resampled in float from the pixels as they are, then normalized: the taps of each output add up
  // to one, so alpha·Σ w p + beta is the resampling of alpha·p + beta, with no rounding in between.
  const std::uint8_t* first = roi.data;
  const auto stride = static_cast<std::size_t>(roi.step[0]);
  if (source_format_ == PixelFormat::gray16) {
    vertical_pass<std::uint16_t>(first, stride, crop_.width, resized_height_, taps_y_.start, taps_y_.index, taps_y_.weight,
                                 columns_.data());
  } else {
    vertical_pass<std::uint8_t>(first, stride, crop_.width, resized_height_, taps_y_.start, taps_y_.index, taps_y_.weight,
                                columns_.data());
  }
  const auto alpha = static_cast<float>(alpha_), beta = static_cast<float>(beta_);
  for (int y = 0; y < resized_height_; ++y) {
    const float* row = columns_.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(crop_.width);
    float* dst = resized + static_cast<std::size_t>(y) * static_cast<std::size_t>(resized_width_);
    for (int x = 0; x < resized_width_; ++x) {
      float sum = 0.0f;
      for (int k = taps_x_.start[x]; k < taps_x_.start[x + 1]; ++k) sum += taps_x_.weight[k] * row[taps_x_.index[k]];
      dst[x] = alpha * sum + beta;
    }
  }
  if (turned) permute(out);
}

void Preprocessor::permute(float* out) const {
  for (std::size_t i = 0; i < permutation_.size(); ++i) out[i] = resized_[static_cast<std::size_t>(permutation_[i])];
}

}  // namespace hmdtrack

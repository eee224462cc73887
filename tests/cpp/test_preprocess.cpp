// SPDX-License-Identifier: Apache-2.0
// Crops, resizes and normalization against values worked out by hand.
#include <gtest/gtest.h>

#include <vector>

#include "hmdtrack/error.hpp"
#include "hmdtrack/preprocess.hpp"

using namespace hmdtrack;

namespace {

ModelInput input(int w, int h, double mean = 0.0, double std = 1.0) {
  ModelInput in;
  in.role = CameraRole::mouth;
  in.name = "mouth";
  in.width = w;
  in.height = h;
  in.normalization = {mean, std};
  return in;
}

Image image(int w, int h, const std::vector<int>& pixels) {
  Image img(w, h, PixelFormat::gray8);
  for (std::size_t i = 0; i < pixels.size(); ++i) img.data()[i] = static_cast<std::uint8_t>(pixels[i]);
  return img;
}

// 4x4 test image, row-major.
const std::vector<int> kPixels = {0,   10,  20,  30,   //
                                  40,  50,  60,  70,   //
                                  80,  90,  100, 110,  //
                                  120, 130, 140, 255};

}  // namespace

TEST(Preprocess, NormalizationAtInputSize) {
  Image img = image(4, 4, kPixels);
  Preprocessor p(input(4, 4, 0.5, 0.25), 4, 4, PixelFormat::gray8);
  std::vector<float> out(16);
  p.run(img.view(), out.data());
  for (int i = 0; i < 16; ++i) EXPECT_NEAR(out[i], (kPixels[i] / 255.0 - 0.5) / 0.25, 1e-6) << i;
  EXPECT_NEAR(out[0], -2.0, 1e-6);
  EXPECT_NEAR(out[15], 2.0, 1e-6);
}

TEST(Preprocess, Gray16UsesItsFullRange) {
  Image img(2, 1, PixelFormat::gray16);
  auto* p16 = reinterpret_cast<std::uint16_t*>(img.data());
  p16[0] = 0;
  p16[1] = 65535;
  Preprocessor p(input(2, 1, 0.5, 0.5), 2, 1, PixelFormat::gray16);
  std::vector<float> out(2);
  p.run(img.view(), out.data());
  EXPECT_NEAR(out[0], -1.0, 1e-6);
  EXPECT_NEAR(out[1], 1.0, 1e-6);
}

TEST(Preprocess, HalvingAveragesTwoByTwoBlocks) {
  Image img = image(4, 4, kPixels);
  Preprocessor p(input(2, 2), 4, 4, PixelFormat::gray8);
  std::vector<float> out(4);
  p.run(img.view(), out.data());
  const double blocks[4] = {(0 + 10 + 40 + 50) / 4.0, (20 + 30 + 60 + 70) / 4.0, (80 + 90 + 120 + 130) / 4.0,
                            (100 + 110 + 140 + 255) / 4.0};
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(out[i], blocks[i] / 255.0, 1e-6) << i;
}

TEST(Preprocess, CropTakesTheBox) {
  Image img = image(4, 4, kPixels);
  Preprocessor p(input(2, 2), 4, 4, PixelFormat::gray8, CropBox{1, 2, 2, 2});
  std::vector<float> out(4);
  p.run(img.view(), out.data());
  const int want[4] = {90, 100, 130, 140};
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(out[i], want[i] / 255.0, 1e-6) << i;
}

TEST(Preprocess, CropThenHalve) {
  Image img = image(4, 4, kPixels);
  Preprocessor p(input(1, 1), 4, 4, PixelFormat::gray8, CropBox{2, 2, 2, 2});
  float out = 0;
  p.run(img.view(), &out);
  EXPECT_NEAR(out, (100 + 110 + 140 + 255) / 4.0 / 255.0, 1e-6);
}

TEST(Preprocess, DoublingIsBilinearWithHalfPixelCentres) {
  // A 2x1 row [0, 200] enlarged to 4x1: output x samples source x' = (x + 0.5) / 2 − 0.5,
  // clamped at the borders: x'= 0 (clamped), 0.25, 0.75, 1 (clamped).
  Image img = image(2, 1, {0, 200});
  Preprocessor p(input(4, 1), 2, 1, PixelFormat::gray8);
  std::vector<float> out(4);
  p.run(img.view(), out.data());
  const double want[4] = {0, 50, 150, 200};
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(out[i], want[i] / 255.0, 1e-6) << i;
}

TEST(Preprocess, RespectsSourceStride) {
  // Two rows of 2 pixels inside rows of 3 bytes; the padding byte must be ignored.
  const std::uint8_t bytes[6] = {10, 20, 99, 30, 40, 99};
  ImageView view{bytes, 2, 2, 3, PixelFormat::gray8};
  Preprocessor p(input(2, 2), 2, 2, PixelFormat::gray8);
  std::vector<float> out(4);
  p.run(view, out.data());
  EXPECT_NEAR(out[2], 30 / 255.0, 1e-6);
  EXPECT_NEAR(out[3], 40 / 255.0, 1e-6);
}

TEST(Preprocess, CropOutsideTheImageIsRefused) {
  EXPECT_THROW(Preprocessor(input(2, 2), 4, 4, PixelFormat::gray8, CropBox{3, 0, 2, 2}), Error);
  EXPECT_THROW(Preprocessor(input(2, 2), 4, 4, PixelFormat::gray8, CropBox{0, 0, 0, 2}), Error);
  EXPECT_THROW(Preprocessor(input(2, 2), 4, 4, PixelFormat::gray8, CropBox{-1, 0, 2, 2}), Error);
}

TEST(Preprocess, ImageOfAnotherSizeIsRefused) {
  Preprocessor p(input(2, 2), 4, 4, PixelFormat::gray8);
  Image img = image(2, 2, {1, 2, 3, 4});
  std::vector<float> out(4);
  EXPECT_THROW(p.run(img.view(), out.data()), Error);
}

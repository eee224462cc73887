// SPDX-License-Identifier: Apache-2.0
// Crops, resizes and normalization against values worked out by hand.
#include <gtest/gtest.h>

#include <cmath>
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

TEST(Preprocess, CropMadeForImagesOfAnotherSizeIsRefused) {
  // A headset calibration's box at 2,2 2x2 made for 4x4 images lies inside 6x6 ones too, and takes another part of
  // the face there: refused with both sizes named. Made for 4x4 (or for no size in particular) it is taken.
  CropBox box{2, 2, 2, 2};
  box.image_width = box.image_height = 4;
  try {
    Preprocessor(input(2, 2), 6, 6, PixelFormat::gray8, box);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "crop box of mouth was made for 4x4 images (the headset calibration's resolution of that "
                           "camera), the camera's are 6x6: calibrate the headset at the resolution its cameras run at");
  }
  EXPECT_NO_THROW(Preprocessor(input(2, 2), 4, 4, PixelFormat::gray8, box));
  EXPECT_NO_THROW(Preprocessor(input(2, 2), 6, 6, PixelFormat::gray8, CropBox{2, 2, 2, 2}));
}

TEST(Preprocess, ImageOfAnotherSizeIsRefused) {
  Preprocessor p(input(2, 2), 4, 4, PixelFormat::gray8);
  Image img = image(2, 2, {1, 2, 3, 4});
  std::vector<float> out(4);
  EXPECT_THROW(p.run(img.view(), out.data()), Error);
}

TEST(Preprocess, RotatedAndFlippedCrops) {
  // A 3x2 crop (x 1..3, y 1..2) of the 4x4 image, at input size, turned: values by hand.
  Image img = image(4, 4, kPixels);
  auto run = [&](int w, int h, int rotation, Flip flip) {
    CropBox box{1, 1, 3, 2, rotation, flip};
    Preprocessor p(input(w, h, 0.0, 1.0 / 255.0), 4, 4, PixelFormat::gray8, box);  // x = p in 0..255
    std::vector<float> out(static_cast<std::size_t>(w * h));
    p.run(img.view(), out.data());
    std::vector<int> v;
    for (float f : out) v.push_back(static_cast<int>(std::lround(f)));
    return v;
  };
  // The crop:  50  60  70
  //            90 100 110
  EXPECT_EQ(run(3, 2, 0, Flip::none), (std::vector<int>{50, 60, 70, 90, 100, 110}));
  EXPECT_EQ(run(3, 2, 0, Flip::horizontal), (std::vector<int>{70, 60, 50, 110, 100, 90}));
  EXPECT_EQ(run(3, 2, 0, Flip::vertical), (std::vector<int>{90, 100, 110, 50, 60, 70}));
  EXPECT_EQ(run(3, 2, 180, Flip::none), (std::vector<int>{110, 100, 90, 70, 60, 50}));
  // A quarter turn counter-clockwise: 2 wide, 3 high; the crop's right column becomes the top row.
  EXPECT_EQ(run(2, 3, 90, Flip::none), (std::vector<int>{70, 110, 60, 100, 50, 90}));
  EXPECT_EQ(run(2, 3, 270, Flip::none), (std::vector<int>{90, 50, 100, 60, 110, 70}));
  EXPECT_EQ(run(2, 3, 90, Flip::horizontal), (std::vector<int>{110, 70, 100, 60, 90, 50}));
  EXPECT_THROW(Preprocessor(input(3, 2), 4, 4, PixelFormat::gray8, CropBox{1, 1, 3, 2, 45, Flip::none}), Error);
}

TEST(Preprocess, YuyvTakesTheLumaBytes) {
  // 2x1 YUYV: Y0 U Y1 V.
  const std::uint8_t yuyv[4] = {51, 200, 102, 10};
  Preprocessor p(input(2, 1, 0.0, 1.0 / 255.0), 2, 1, PixelFormat::yuyv);
  std::vector<float> out(2);
  p.run({yuyv, 2, 1, 4, PixelFormat::yuyv}, out.data());
  EXPECT_NEAR(out[0], 51, 1e-4);
  EXPECT_NEAR(out[1], 102, 1e-4);
}

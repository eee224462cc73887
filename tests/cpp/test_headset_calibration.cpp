// SPDX-License-Identifier: Apache-2.0
// The headset calibration file as the SDK reads it (the calibration tool writes it; the Python test
// tests/python/test_live.py checks the two agree on a file the tool wrote).
#include <gtest/gtest.h>

#include <fstream>
#include <regex>

#include "hmdtrack/error.hpp"
#include "hmdtrack/headset_calibration.hpp"
#include "temp_dir.hpp"

using namespace hmdtrack;
using hmdtrack::test::TempDir;

namespace {

const char* kGood = R"(format: hmdtrack-headset-calibration
version: 1
headset_id: sim-0
method: board
T_rig_head: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
cameras:
  mouth:
    resolution: [200, 200]
    camera_model: pinhole
    intrinsics: [100, 100, 99.5, 99.5]
    distortion_model: radial-tangential
    distortion_coefficients: [-0.2, 0.06, 0, 0]
    T_head_cam: [1, 0, 0, 0, 0, 1, 0, -0.1, 0, 0, 1, 0.05, 0, 0, 0, 1]
    crop: {x: 29, y: 34, width: 142, height: 142, rotation_deg: 90.0, flip: horizontal}
  eye_left:
    resolution: [200, 200]
    intrinsics: [104, 104, 99.5, 99.5]
    T_head_cam: [1, 0, 0, 0.03, 0, 1, 0, 0, 0, 0, 1, 0.03, 0, 0, 0, 1]
    crop: {x: 0, y: 0, width: 200, height: 200}
)";

std::string replace(std::string text, const std::string& from, const std::string& to) {
  return std::regex_replace(text, std::regex(from), to, std::regex_constants::format_first_only);
}

}  // namespace

TEST(HeadsetCalibration, ReadsCamerasAndCrops) {
  TempDir dir;
  const auto path = dir.path() / "headset.yaml";
  std::ofstream(path) << kGood;
  const HeadsetCalibration cal = HeadsetCalibration::load(path);
  EXPECT_EQ(cal.headset_id, "sim-0");
  ASSERT_EQ(cal.cameras.size(), 2u);
  const CameraCalibration& m = cal.cameras.at(CameraRole::mouth);
  EXPECT_EQ(m.width, 200);
  EXPECT_DOUBLE_EQ(m.intrinsics[2], 99.5);
  EXPECT_DOUBLE_EQ(m.T_head_cam[7], -0.1);
  EXPECT_EQ(m.crop.x, 29);
  EXPECT_EQ(m.crop.width, 142);
  EXPECT_EQ(m.crop.rotation_deg, 90);
  EXPECT_EQ(m.crop.flip, Flip::horizontal);
  EXPECT_EQ(cal.crops().at(CameraRole::eye_left).width, 200);
  // Each box says the images it was made for: the camera's resolution.
  EXPECT_EQ(m.crop.image_width, 200);
  EXPECT_EQ(cal.crops().at(CameraRole::eye_left).image_height, 200);
}

TEST(HeadsetCalibration, BadFilesNameTheField) {
  TempDir dir;
  const auto path = dir.path() / "headset.yaml";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {replace(kGood, "hmdtrack-headset-calibration", "other"), "format"},
      {replace(kGood, "version: 1", "version: 2"), "version"},
      {replace(kGood, "  mouth:", "  nose:"), "nose"},
      {replace(kGood, "x: 29", "x: 150"), "crop"},
      {replace(kGood, "rotation_deg: 90.0", "rotation_deg: 45"), "rotation_deg"},
      {replace(kGood, "flip: horizontal", "flip: sideways"), "flip"},
      {replace(kGood, "intrinsics: \\[100, 100", "intrinsics: [-100, 100"), "intrinsics"},
      {replace(kGood, "0.05, 0, 0, 0, 1\\]", "0.05, 0, 0, 1, 1]"), "T_head_cam"},
      {replace(kGood, "T_head_cam: \\[1, 0, 0, 0, 0, 1, 0, -0.1", "T_head_cam: [2, 0, 0, 0, 0, 1, 0, -0.1"), "orthonormal"},
      {replace(kGood, "T_head_cam: \\[1, 0, 0, 0, 0, 1, 0, -0.1", "T_head_cam: [-1, 0, 0, 0, 0, 1, 0, -0.1"), "mirror"},
      {replace(kGood, "    crop: \\{x: 0, y: 0, width: 200, height: 200\\}\n", ""), "crop"},
      {std::string(kGood).substr(0, 200), ""},  // truncated
      {"[unclosed", ""},
  };
  for (const auto& [text, field] : cases) {
    std::ofstream(path) << text;
    try {
      HeadsetCalibration::load(path);
      ADD_FAILURE() << "accepted:\n" << text;
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(path.string()), std::string::npos) << msg;
      if (!field.empty()) EXPECT_NE(msg.find(field), std::string::npos) << msg;
    }
  }
}

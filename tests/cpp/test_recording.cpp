// SPDX-License-Identifier: Apache-2.0
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <fstream>
#include <stdexcept>

#include "hmdtrack/error.hpp"
#include "hmdtrack/recording.hpp"
#include "temp_dir.hpp"

namespace fs = std::filesystem;
using namespace hmdtrack;
using hmdtrack::test::read_text;
using hmdtrack::test::TempDir;
using hmdtrack::test::write_text;

namespace {

constexpr int kW = 8;
constexpr int kH = 6;

Image pattern(int seed, PixelFormat format = PixelFormat::gray8) {
  Image img(kW, kH, format);
  for (std::size_t i = 0; i < img.size_bytes(); ++i) img.data()[i] = static_cast<std::uint8_t>(i * 7 + seed * 13);
  return img;
}

CameraInfo camera(CameraRole role, PixelFormat format = PixelFormat::gray8) {
  CameraInfo cam;
  cam.role = role;
  cam.width = kW;
  cam.height = kH;
  cam.format = format;
  cam.rate_hz = 90.0;
  cam.intrinsics = {100.5, 101.25, 3.5, 2.5};
  cam.distortion = {0.1, -0.02, 0.001, 0.0005};
  cam.T_BS = {1, 0, 0, 0.01, 0, 1, 0, -0.02, 0, 0, 1, 0.03, 0, 0, 0, 1};
  return cam;
}

// Three cameras, four frames each, and a ground-truth table.
fs::path write_small_recording(const fs::path& root) {
  RecordingInfo info;
  info.domain = "synthetic";
  info.headset_id = "test-headset";
  info.metadata["seed"] = "42";
  RecordingWriter w(root, info);
  for (CameraRole role : kHeadsetRoles) w.add_camera(camera(role));
  for (int i = 0; i < 4; ++i) {
    for (std::size_t c = 0; c < 3; ++c) w.write_frame(c, 1000000000LL + i * 11111111LL + static_cast<Timestamp>(c) * 1000, pattern(i + int(c)).view());
  }
  GroundTruthTable z;
  z.columns = {"z0", "z1"};
  z.timestamps = {1000000000LL, 1011111111LL};
  z.values = {0.5, -1.25, 1e-7, 3.0};
  w.write_groundtruth("z", z);
  w.write_transforms("T_head_cam", {{"mouth", {1, 0, 0, 0.5, 0, 1, 0, -0.25, 0, 0, 1, 0.125, 0, 0, 0, 1}},
                                    {"eye_left", {0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}}});
  w.close();
  return root;
}

template <typename F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

TEST(Recording, RoundTrip) {
  TempDir tmp;
  const fs::path root = write_small_recording(tmp.path() / "rec");
  RecordingReader r(root);
  EXPECT_EQ(r.info().domain, "synthetic");
  EXPECT_EQ(r.info().headset_id, "test-headset");
  EXPECT_EQ(r.info().metadata.at("seed"), "42");
  ASSERT_EQ(r.cameras().size(), 3u);
  for (std::size_t c = 0; c < 3; ++c) {
    const CameraInfo& cam = r.cameras()[c];
    const CameraInfo want = camera(kHeadsetRoles[c]);
    EXPECT_EQ(cam.name, "cam" + std::to_string(c));
    EXPECT_EQ(cam.role, want.role);
    EXPECT_EQ(cam.width, kW);
    EXPECT_EQ(cam.height, kH);
    EXPECT_DOUBLE_EQ(cam.rate_hz, 90.0);
    EXPECT_EQ(cam.intrinsics, want.intrinsics);
    EXPECT_EQ(cam.distortion, want.distortion);
    EXPECT_EQ(cam.T_BS, want.T_BS);
    ASSERT_EQ(r.frames(c).size(), 4u);
    for (int i = 0; i < 4; ++i) {
      EXPECT_EQ(r.frames(c)[i].timestamp, 1000000000LL + i * 11111111LL + static_cast<Timestamp>(c) * 1000);
      Image img;
      r.read_image(c, i, img);
      const Image want_img = pattern(i + int(c));
      ASSERT_EQ(img.size_bytes(), want_img.size_bytes());
      EXPECT_TRUE(std::equal(img.data(), img.data() + img.size_bytes(), want_img.data()));
    }
  }
  EXPECT_EQ(r.camera_for_role(CameraRole::eye_right), 2u);
  GroundTruthTable z = r.read_groundtruth("z");
  EXPECT_EQ(z.columns, (std::vector<std::string>{"z0", "z1"}));
  EXPECT_EQ(z.timestamps, (std::vector<Timestamp>{1000000000LL, 1011111111LL}));
  EXPECT_EQ(z.values, (std::vector<double>{0.5, -1.25, 1e-7, 3.0}));  // shortest round-trip text is exact
  EXPECT_EQ(r.info().groundtruth, (std::vector<std::string>{"z.csv", "T_head_cam.yaml"}));
  TransformSet t = r.read_transforms("T_head_cam");
  ASSERT_EQ(t.size(), 2u);
  EXPECT_EQ(t.at("mouth")[3], 0.5);
  EXPECT_EQ(t.at("eye_left")[1], -1.0);
  EXPECT_THROW(r.read_transforms("z"), Error);
}

TEST(Recording, RoundTripGray16) {
  TempDir tmp;
  RecordingInfo info;
  RecordingWriter w(tmp.path() / "rec", info);
  w.add_camera(camera(CameraRole::mouth, PixelFormat::gray16));
  Image img(kW, kH, PixelFormat::gray16);
  auto* p = reinterpret_cast<std::uint16_t*>(img.data());
  for (int i = 0; i < kW * kH; ++i) p[i] = static_cast<std::uint16_t>(i * 1000 + 7);
  w.write_frame(0, 5, img.view());
  w.close();
  RecordingReader r(tmp.path() / "rec");
  Image back;
  r.read_image(0, 0, back);
  EXPECT_EQ(back.format(), PixelFormat::gray16);
  EXPECT_TRUE(std::equal(back.data(), back.data() + back.size_bytes(), img.data()));
}

TEST(Recording, WriterRefusesBadInput) {
  TempDir tmp;
  RecordingWriter w(tmp.path() / "rec", RecordingInfo{});
  w.add_camera(camera(CameraRole::mouth));
  EXPECT_THROW(w.add_camera(camera(CameraRole::mouth)), Error);  // role taken
  w.write_frame(0, 10, pattern(0).view());
  EXPECT_NE(error_of([&] { w.write_frame(0, 10, pattern(0).view()); }).find("not after"), std::string::npos);
  Image wrong(kW + 1, kH, PixelFormat::gray8);
  EXPECT_NE(error_of([&] { w.write_frame(0, 20, wrong.view()); }).find("expected 8x6 gray8"), std::string::npos);
  w.close();
  EXPECT_NE(error_of([&] { RecordingWriter again(tmp.path() / "rec", RecordingInfo{}); }).find("already holds a recording"), std::string::npos);
  // An abandoned one has frames and no description: refused too, and said to be unfinished.
  RecordingWriter left(tmp.path() / "left", RecordingInfo{});
  left.add_camera(camera(CameraRole::mouth));
  left.write_frame(0, 10, pattern(0).view());
  left.abandon();
  EXPECT_EQ(error_of([&] { RecordingWriter again(tmp.path() / "left", RecordingInfo{}); }),
            (tmp.path() / "left").string() + ": already holds an unfinished recording (mav0/ without hmdtrack.yaml: a "
            "writer that failed or was interrupted); refusing to overwrite it: remove it first");
}

TEST(Recording, AWriterDestroyedByAnExceptionLeavesNoDescriptionOneLeftOpenStillCloses) {
  TempDir tmp;
  try {
    RecordingWriter w(tmp.path() / "failed", RecordingInfo{});
    w.add_camera(camera(CameraRole::mouth));
    w.write_frame(0, 10, pattern(0).view());
    throw std::runtime_error("the capture failed");
  } catch (const std::runtime_error&) {
  }
  EXPECT_TRUE(fs::exists(tmp.path() / "failed" / "mav0" / "cam0" / "data.csv"));  // what was written stays
  EXPECT_FALSE(fs::exists(tmp.path() / "failed" / "hmdtrack.yaml"));  // but nothing claims it whole
  EXPECT_NE(error_of([&] { RecordingReader r(tmp.path() / "failed"); }).find("hmdtrack.yaml"), std::string::npos);
  {
    RecordingWriter w(tmp.path() / "open", RecordingInfo{});  // never closed: the destructor closes it
    w.add_camera(camera(CameraRole::mouth));
    w.write_frame(0, 10, pattern(0).view());
  }
  RecordingReader r(tmp.path() / "open");
  EXPECT_EQ(r.frames(0).size(), 1u);
  for (const auto& entry : fs::recursive_directory_iterator(tmp.path())) {  // every file written whole, renamed
    EXPECT_EQ(entry.path().string().find(".partial"), std::string::npos) << entry.path();
  }
}

class CorruptRecording : public ::testing::Test {
 protected:
  void SetUp() override { root = write_small_recording(tmp.path() / "rec"); }
  fs::path cam(int c) const { return root / "mav0" / ("cam" + std::to_string(c)); }
  std::string open_error() const {
    return error_of([&] { RecordingReader r(root); });
  }
  void replace_in(const fs::path& file, const std::string& from, const std::string& to) {
    std::string text = read_text(file);
    const auto at = text.find(from);
    ASSERT_NE(at, std::string::npos) << from;
    text.replace(at, from.size(), to);
    write_text(file, text);
  }
  TempDir tmp;
  fs::path root;
};

TEST_F(CorruptRecording, MissingImageNamesCsvLine) {
  const auto& name = "1011112111.png";  // cam1, row 2 (line 3)
  fs::remove(cam(1) / "data" / name);
  const std::string e = open_error();
  EXPECT_NE(e.find((cam(1) / "data.csv").string() + ":3:"), std::string::npos) << e;
  EXPECT_NE(e.find("does not exist"), std::string::npos) << e;
}

TEST_F(CorruptRecording, GarbledRow) {
  replace_in(cam(0) / "data.csv", "1011111111,1011111111.png", "10111x1111,1011111111.png");
  const std::string e = open_error();
  EXPECT_NE(e.find((cam(0) / "data.csv").string() + ":3: timestamp '10111x1111'"), std::string::npos) << e;
}

TEST_F(CorruptRecording, RowWithThreeFields) {
  replace_in(cam(2) / "data.csv", "1000002000,1000002000.png", "1000002000,1000002000.png,extra");
  EXPECT_NE(open_error().find(":2: expected 2 fields"), std::string::npos) << open_error();
}

TEST_F(CorruptRecording, TimestampGoingBackwards) {
  replace_in(cam(0) / "data.csv", "1022222222,1022222222.png", "1000000001,1022222222.png");
  const std::string e = open_error();
  EXPECT_NE(e.find(":4: timestamp 1000000001 is not after the previous row's 1011111111"), std::string::npos) << e;
}

TEST_F(CorruptRecording, DuplicateTimestamp) {
  replace_in(cam(0) / "data.csv", "1022222222,1022222222.png", "1011111111,1022222222.png");
  EXPECT_NE(open_error().find(":4: timestamp 1011111111 is not after"), std::string::npos);
}

TEST_F(CorruptRecording, PathTraversalInFilename) {
  replace_in(cam(0) / "data.csv", "1000000000,1000000000.png", "1000000000,../../../etc/passwd");
  EXPECT_NE(open_error().find("must be a plain file name"), std::string::npos);
}

TEST_F(CorruptRecording, MissingHeader) {
  replace_in(cam(0) / "data.csv", "#timestamp [ns],filename\n", "");
  EXPECT_NE(open_error().find(":1: expected the header"), std::string::npos) << open_error();
}

TEST_F(CorruptRecording, MissingSensorYaml) {
  fs::remove(cam(1) / "sensor.yaml");
  EXPECT_NE(open_error().find((cam(1) / "sensor.yaml").string() + ": missing"), std::string::npos);
}

TEST_F(CorruptRecording, BadRoleInSensorYaml) {
  replace_in(cam(1) / "sensor.yaml", "role: eye_left", "role: nose");
  EXPECT_NE(open_error().find("field 'role': expected mouth, eye_left, eye_right or rig, got 'nose'"), std::string::npos) << open_error();
}

TEST_F(CorruptRecording, DuplicateRole) {
  replace_in(cam(1) / "sensor.yaml", "role: eye_left", "role: mouth");
  EXPECT_NE(open_error().find("already taken"), std::string::npos);
}

TEST_F(CorruptRecording, BadResolution) {
  replace_in(cam(0) / "sensor.yaml", "resolution: [8, 6]", "resolution: [8]");
  EXPECT_NE(open_error().find("field 'resolution': expected 2 numbers, got 1"), std::string::npos) << open_error();
}

TEST_F(CorruptRecording, YamlSyntaxErrorNamesLine) {
  replace_in(cam(0) / "sensor.yaml", "rate_hz: 90", "rate_hz: [90");
  const std::string e = open_error();
  EXPECT_NE(e.find((cam(0) / "sensor.yaml").string() + ":"), std::string::npos) << e;
  EXPECT_NE(e.find("not valid YAML"), std::string::npos) << e;
}

TEST_F(CorruptRecording, UnknownDomain) {
  replace_in(root / "hmdtrack.yaml", "domain: synthetic", "domain: imaginary");
  EXPECT_NE(open_error().find("field 'domain': expected 'real' or 'synthetic', got 'imaginary'"), std::string::npos);
}

TEST_F(CorruptRecording, MisspelledOrTruncatedDescription) {
  replace_in(root / "hmdtrack.yaml", "groundtruth:", "groundtruht:");  // a typo would lose the ground truth
  std::string e = open_error();
  EXPECT_NE(e.find("field 'groundtruht': is not a field of this file (expected format_version, domain, headset_id, "
                   "groundtruth, metadata"), std::string::npos) << e;
  // Cut in the middle of a key, as a file written by something else and killed half-way can be (yaml-cpp takes
  // the last word for a key without a value).
  std::ofstream(root / "hmdtrack.yaml", std::ios::trunc) << "format_version: 1\ndomain: real\nheadset_i";
  e = open_error();
  EXPECT_NE(e.find("field 'headset_i': is not a field of this file"), std::string::npos) << e;
  std::ofstream(root / "hmdtrack.yaml", std::ios::trunc) << "format_version: 1\ndomain: real\nmetadata:\n  seed: \"1\"\n  d";
  e = open_error();
  EXPECT_NE(e.find("field 'metadata.d': has no value (a truncated file?)"), std::string::npos) << e;
}

TEST_F(CorruptRecording, MissingDescription) {
  fs::remove(root / "hmdtrack.yaml");
  EXPECT_NE(open_error().find("hmdtrack.yaml: missing"), std::string::npos);
}

TEST_F(CorruptRecording, ListedGroundTruthMissing) {
  fs::remove(root / "groundtruth" / "z.csv");
  EXPECT_NE(open_error().find("lists 'z.csv' but"), std::string::npos);
}

TEST_F(CorruptRecording, ImageOfWrongSize) {
  cv::Mat big(kH + 2, kW, CV_8UC1, cv::Scalar(3));
  cv::imwrite((cam(0) / "data" / "1000000000.png").string(), big);
  RecordingReader r(root);
  Image img;
  const std::string e = error_of([&] { r.read_image(0, 0, img); });
  EXPECT_NE(e.find("1000000000.png: image is 8x8 with 1 channel(s) of 8-bit, expected 8x6 gray8"), std::string::npos) << e;
}

TEST_F(CorruptRecording, ImageInColour) {
  cv::Mat colour(kH, kW, CV_8UC3, cv::Scalar(1, 2, 3));
  cv::imwrite((cam(0) / "data" / "1000000000.png").string(), colour);
  RecordingReader r(root);
  Image img;
  EXPECT_NE(error_of([&] { r.read_image(0, 0, img); }).find("with 3 channel(s)"), std::string::npos);
}

TEST_F(CorruptRecording, TruncatedPng) {
  const fs::path png = cam(0) / "data" / "1000000000.png";
  const std::string bytes = read_text(png);
  write_text(png, bytes.substr(0, bytes.size() / 2));
  RecordingReader r(root);
  Image img;
  EXPECT_NE(error_of([&] { r.read_image(0, 0, img); }).find("1000000000.png: cannot decode image"), std::string::npos);
}

TEST_F(CorruptRecording, NotAnImage) {
  write_text(cam(0) / "data" / "1000000000.png", "this is not a PNG");
  RecordingReader r(root);
  Image img;
  EXPECT_NE(error_of([&] { r.read_image(0, 0, img); }).find("cannot decode image"), std::string::npos);
}

TEST_F(CorruptRecording, GroundTruthBadNumber) {
  replace_in(root / "groundtruth" / "z.csv", "-1.25", "nan");
  RecordingReader r(root);
  const std::string e = error_of([&] { r.read_groundtruth("z"); });
  EXPECT_NE(e.find("z.csv:2: column 'z1': 'nan' is not a finite number"), std::string::npos) << e;
}

TEST_F(CorruptRecording, TransformWithBadLastRow) {
  replace_in(root / "groundtruth" / "T_head_cam.yaml", "0, 0, 0, 1]", "0, 0, 2, 1]");
  RecordingReader r(root);
  const std::string e = error_of([&] { r.read_transforms("T_head_cam"); });
  EXPECT_NE(e.find("T_head_cam.yaml: field 'eye_left': the last row"), std::string::npos) << e;
}

TEST_F(CorruptRecording, GroundTruthEntryThatIsAPath) {
  replace_in(root / "hmdtrack.yaml", "z.csv", "../z.csv");
  EXPECT_NE(open_error().find("is not a plain file name"), std::string::npos) << open_error();
}

TEST_F(CorruptRecording, GroundTruthShortRow) {
  replace_in(root / "groundtruth" / "z.csv", ",3", "");
  RecordingReader r(root);
  EXPECT_NE(error_of([&] { r.read_groundtruth("z"); }).find("z.csv:3: expected 3 fields, got 2"), std::string::npos);
}

TEST(Recording, RigCamerasBesideTheHeadset) {
  TempDir tmp;
  RecordingWriter w(tmp.path() / "rec", RecordingInfo{});
  for (CameraRole role : kHeadsetRoles) w.add_camera(camera(role));
  w.add_camera(camera(CameraRole::rig));
  w.add_camera(camera(CameraRole::rig));  // a rig has many cameras
  for (std::size_t c = 0; c < 5; ++c) w.write_frame(c, 7, pattern(int(c)).view());
  w.close();
  RecordingReader r(tmp.path() / "rec");
  ASSERT_EQ(r.cameras().size(), 5u);
  EXPECT_EQ(r.cameras()[4].role, CameraRole::rig);
  EXPECT_EQ(r.camera_for_role(CameraRole::rig), 3u);
  EXPECT_EQ(r.camera_for_role(CameraRole::eye_right), 2u);
}

TEST(Recording, AcceptsOpenCvYamlDirective) {
  TempDir tmp;
  const fs::path root = write_small_recording(tmp.path() / "rec");
  const fs::path sensor = root / "mav0" / "cam0" / "sensor.yaml";
  write_text(sensor, "%YAML:1.0\n" + read_text(sensor));
  RecordingReader r(root);
  EXPECT_EQ(r.cameras()[0].width, kW);
}

TEST(Recording, NotAFolder) {
  EXPECT_NE(error_of([] { RecordingReader r("/nonexistent/recording"); }).find("/nonexistent/recording: not a folder"), std::string::npos);
}

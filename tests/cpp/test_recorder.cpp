// SPDX-License-Identifier: Apache-2.0
// The Recorder: a source's frames into a recording the reader reads back as they were — a replayed
// recording round trip bit for bit, pushed frames with a neutral hold and a calibration, what it counts and
// what it refuses. (Live V4L2 cameras through the fake device: test_v4l2.cpp.)
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "hmdtrack/error.hpp"
#include "hmdtrack/recorder.hpp"
#include "hmdtrack/recording.hpp"
#include "hmdtrack/source.hpp"
#include "temp_dir.hpp"

using namespace hmdtrack;
using namespace std::chrono_literals;
using hmdtrack::test::TempDir;
namespace fs = std::filesystem;

namespace {

const fs::path kRecording = fs::path(HMDTRACK_SOURCE_DIR) / "tests" / "fixtures" / "sim-real";

bool same_pixels(const Image& a, const Image& b) {
  if (a.width() != b.width() || a.height() != b.height() || a.format() != b.format()) return false;
  const auto n = static_cast<std::size_t>(a.stride()) * static_cast<std::size_t>(a.height());
  return std::equal(a.data(), a.data() + n, b.data());
}

/// A gray8 mouth frame over `pixels` (4x2 unless said), captured at `t`.
Frame mouth_frame(const std::vector<std::uint8_t>& pixels, Timestamp t, int width = 4, int height = 2) {
  Frame f;
  f.role = CameraRole::mouth;
  f.width = width;
  f.height = height;
  f.stride = width;
  f.data = pixels.data();
  f.device_ns = t;
  return f;
}

/// An integrator's source that breaks its own declaration: a 4x2 mouth camera delivering an 8x8 frame.
class LyingSource : public FrameSource {
 public:
  std::vector<SourceCamera> cameras() const override { return {{CameraRole::mouth, 4, 2, PixelFormat::gray8, 30.0}}; }
  void start(FrameSink sink) override {
    FrameRef f = pool_.acquire();
    f.header().width = 8;
    f.header().height = 8;
    f.header().stride = 8;
    f.header().device_ns = 1;
    sink(std::move(f));
  }
  void stop() override {}
  bool finished() const override { return true; }
  SourceStats stats() const override { return {}; }

 private:
  FramePool pool_{1, 64};
};

}  // namespace

TEST(Recorder, AReplayedRecordingIsWrittenAgainFrameForFrame) {
  TempDir dir;
  RecorderOptions options;
  options.lossless = true;
  options.buffers = 8;  // fewer than the recording's frames: the replay waits for the writers
  Recorder lossless(std::make_unique<ReplaySource>(kRecording), dir.path() / "lossless", {}, options);
  lossless.start();
  ASSERT_TRUE(lossless.wait(60s));
  lossless.stop();

  const RecordingReader original(kRecording), copy(dir.path() / "lossless");
  ASSERT_EQ(copy.cameras().size(), 3u);
  EXPECT_EQ(copy.info().metadata.at("neutral_hold_end_ns"), original.info().metadata.at("neutral_hold_end_ns"));
  EXPECT_EQ(copy.info().metadata.at("recorded_by").rfind("hmdtrack record ", 0), 0u);
  std::uint64_t frames = 0;
  Image a, b;
  for (CameraRole role : kHeadsetRoles) {
    const std::size_t i = original.camera_for_role(role), j = copy.camera_for_role(role);
    const CameraInfo& ci = original.cameras()[i];
    const CameraInfo& cj = copy.cameras()[j];
    EXPECT_EQ(cj.width, ci.width);
    EXPECT_EQ(cj.height, ci.height);
    EXPECT_EQ(cj.format, ci.format);
    EXPECT_EQ(cj.rate_hz, ci.rate_hz);
    ASSERT_EQ(copy.frames(j).size(), original.frames(i).size()) << to_string(role);
    for (std::size_t k = 0; k < original.frames(i).size(); ++k) {
      EXPECT_EQ(copy.frames(j)[k].timestamp, original.frames(i)[k].timestamp);
      original.read_image(i, k, a);
      copy.read_image(j, k, b);
      EXPECT_TRUE(same_pixels(a, b)) << to_string(role) << " frame " << k;
    }
    frames += original.frames(i).size();
  }
  const RecorderStats s = lossless.stats();
  EXPECT_EQ(s.frames_in, frames);
  EXPECT_EQ(s.written, frames);
  EXPECT_EQ(s.dropped, 0u);
  EXPECT_EQ(s.out_of_order, 0u);
  ASSERT_EQ(s.written_by_camera.size(), 3u);

  // A recorder that never started writes an empty recording; a folder that holds one is refused.
  const fs::path out = dir.path() / "idle";
  Recorder(std::make_unique<ReplaySource>(kRecording), out, {}).stop();
  EXPECT_EQ(RecordingReader(out).frames(0).size(), 0u);
  EXPECT_THROW(Recorder(std::make_unique<ReplaySource>(kRecording), out, {}), Error);
}

TEST(Recorder, PushedFramesWithAHoldACalibrationAndOneOutOfOrder) {
  TempDir dir;
  RecorderOptions options;
  options.lossless = true;
  options.neutral_hold = 250ms;
  HeadsetCalibration calibration;
  CameraCalibration mouth;
  mouth.role = CameraRole::mouth;
  mouth.width = 4;
  mouth.height = 2;
  mouth.intrinsics = {3, 3.5, 1.5, 0.5};
  mouth.distortion = {-0.1, 0.01, 0, 0};
  mouth.T_head_cam = {1, 0, 0, 0.01, 0, 1, 0, -0.08, 0, 0, 1, 0.05, 0, 0, 0, 1};
  calibration.cameras[CameraRole::mouth] = mouth;
  options.calibration = calibration;
  auto source = std::make_unique<PushSource>(std::vector<SourceCamera>{{CameraRole::mouth, 4, 2, PixelFormat::gray8, 30.0}});
  PushSource* push = source.get();
  Recorder recorder(std::move(source), dir.path() / "pushed", {}, options);
  recorder.start();
  std::vector<std::vector<std::uint8_t>> images;
  for (int k = 0; k < 5; ++k) images.push_back({std::uint8_t(k), 1, 2, 3, 4, 5, 6, std::uint8_t(255 - k)});
  ASSERT_TRUE(push->push(mouth_frame(images[0], -5)));  // a negative timestamp: counted, not written, nothing lost
  const std::vector<Timestamp> times = {1'000'000'000, 1'033'333'333, 1'020'000'000, 1'066'666'667, 1'100'000'000};
  for (int k = 0; k < 5; ++k) {
    ASSERT_TRUE(push->push(mouth_frame(images[static_cast<std::size_t>(k)], times[static_cast<std::size_t>(k)])));
    EXPECT_FALSE(recorder.finished());  // a push source is finished only after its end of stream
    // One at a time: the third frame (stamped before the second) reaches the writer after it.
    for (int i = 0; i < 1000 && recorder.stats().written + recorder.stats().out_of_order < std::uint64_t(k + 2); ++i) {
      std::this_thread::sleep_for(1ms);
    }
  }
  push->end_of_stream();
  ASSERT_TRUE(recorder.wait(10s));
  recorder.stop();
  const RecorderStats s = recorder.stats();
  EXPECT_EQ(s.frames_in, 6u);
  EXPECT_EQ(s.written, 4u);
  EXPECT_EQ(s.out_of_order, 2u);

  const RecordingReader rec(dir.path() / "pushed");
  EXPECT_EQ(rec.info().metadata.at("neutral_hold_end_ns"), "1250000000");  // the first frame + 250 ms
  const CameraInfo& cam = rec.cameras()[0];
  EXPECT_EQ(cam.intrinsics, mouth.intrinsics);
  EXPECT_EQ(cam.distortion, mouth.distortion);
  EXPECT_EQ(cam.T_BS, mouth.T_head_cam);
  ASSERT_EQ(rec.frames(0).size(), 4u);
  const std::vector<std::size_t> kept = {0, 1, 3, 4};
  Image im;
  for (std::size_t k = 0; k < kept.size(); ++k) {
    EXPECT_EQ(rec.frames(0)[k].timestamp, times[kept[k]]);
    rec.read_image(0, k, im);
    EXPECT_TRUE(std::equal(im.data(), im.data() + 8, images[kept[k]].begin()));
  }
}

TEST(Recorder, RefusesWhatItCannotRecord) {
  TempDir dir;
  auto two = std::make_unique<PushSource>(std::vector<SourceCamera>{{CameraRole::mouth, 4, 2, PixelFormat::gray8, 30.0},
                                                                    {CameraRole::mouth, 4, 2, PixelFormat::gray8, 30.0}});
  try {
    Recorder r(std::move(two), dir.path() / "a", {});
    ADD_FAILURE() << "two mouth cameras were taken";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("two mouth cameras"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir.path() / "a"));  // a refusal leaves nothing behind: the folder can be used again
  RecorderOptions options;
  HeadsetCalibration calibration;
  CameraCalibration mouth;
  mouth.role = CameraRole::mouth;
  mouth.width = 400;
  mouth.height = 400;
  calibration.cameras[CameraRole::mouth] = mouth;
  options.calibration = calibration;
  try {
    Recorder r(std::make_unique<PushSource>(std::vector<SourceCamera>{{CameraRole::mouth, 4, 2, PixelFormat::gray8, 30.0}}),
               dir.path() / "b", {}, options);
    ADD_FAILURE() << "a calibration for another size was taken";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("calibration's mouth camera is 400x400, the source's 4x2"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir.path() / "b"));
  // A camera the writer refuses (no rate) is found once the writer exists: what it made is taken away again.
  fs::create_directories(dir.path() / "c");
  EXPECT_THROW(Recorder(std::make_unique<PushSource>(std::vector<SourceCamera>{{CameraRole::mouth, 4, 2, PixelFormat::gray8, 0.0}}),
                        dir.path() / "c", {}),
               Error);
  EXPECT_TRUE(fs::exists(dir.path() / "c"));
  EXPECT_TRUE(fs::is_empty(dir.path() / "c"));
  EXPECT_THROW(Recorder(nullptr, dir.path() / "e", {}), Error);
  Recorder lied(std::make_unique<LyingSource>(), dir.path() / "lied", {});
  lied.start();  // the frame is refused before a byte of it is read, and the recording fails
  try {
    lied.stop();
    ADD_FAILURE() << "a frame the source did not declare was recorded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("delivered a 8x8 gray8 mouth frame, not one of its cameras"), std::string::npos)
        << e.what();
  }
  EXPECT_EQ(lied.stats().dropped, 1u);
  RecordingInfo synthetic;
  synthetic.domain = "rendered";
  EXPECT_THROW(Recorder(std::make_unique<ReplaySource>(kRecording), dir.path() / "d", synthetic), Error);
}

TEST(Recorder, AWriterThatFailsLeavesARecordingTheReaderRefuses) {
  TempDir dir;
  const fs::path out = dir.path() / "failed";
  RecorderOptions options;
  options.lossless = true;
  auto source = std::make_unique<PushSource>(std::vector<SourceCamera>{{CameraRole::mouth, 4, 2, PixelFormat::gray8, 30.0}});
  PushSource* push = source.get();
  Recorder recorder(std::move(source), out, {}, options);
  recorder.start();
  const std::vector<std::uint8_t> pixels(8, 7);
  ASSERT_TRUE(push->push(mouth_frame(pixels, 1'000'000'000)));
  for (int i = 0; i < 1000 && recorder.stats().written < 1; ++i) std::this_thread::sleep_for(1ms);
  fs::remove_all(out / "mav0" / "cam0" / "data");  // the disk goes away under the writer
  ASSERT_TRUE(push->push(mouth_frame(pixels, 1'033'333'333)));
  ASSERT_TRUE(push->push(mouth_frame(pixels, 1'066'666'667)));  // taken and let go: the source is not held back
  push->end_of_stream();
  EXPECT_THROW(recorder.wait(10s), Error);  // the failure is told while recording, not only at the end
  EXPECT_TRUE(recorder.failed());
  try {
    recorder.stop();
    ADD_FAILURE() << "stop() did not report the failed write";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot write PNG"), std::string::npos) << e.what();
  }
  EXPECT_EQ(recorder.stats().frames_in, 3u);
  EXPECT_EQ(recorder.stats().written, 1u);
  EXPECT_EQ(recorder.stats().dropped, 1u);  // the frame after the failure: let go, counted
  EXPECT_FALSE(fs::exists(out / "hmdtrack.yaml"));
  EXPECT_THROW(RecordingReader{out}, Error);
  recorder.stop();  // once reported, stop() has nothing more to do
}

TEST(Recorder, AReplayThatFailsIsNotARecordingAndAnAbandonedOneNeither) {
  TempDir dir;
  const fs::path broken = dir.path() / "broken";
  fs::copy(kRecording, broken, fs::copy_options::recursive);
  const RecordingReader original(broken);
  const std::size_t cam = original.camera_for_role(CameraRole::eye_left);
  test::write_text(original.image_path(cam, 10), "not a PNG");
  RecorderOptions options;
  options.lossless = true;
  Recorder recorder(std::make_unique<ReplaySource>(broken), dir.path() / "copy", {}, options);
  recorder.start();
  EXPECT_THROW(recorder.wait(30s), Error);
  EXPECT_THROW(recorder.stop(), Error);
  EXPECT_FALSE(fs::exists(dir.path() / "copy" / "hmdtrack.yaml"));

  auto source = std::make_unique<PushSource>(std::vector<SourceCamera>{{CameraRole::mouth, 4, 2, PixelFormat::gray8, 30.0}});
  PushSource* push = source.get();
  Recorder abandoned(std::move(source), dir.path() / "abandoned", {}, options);
  abandoned.start();
  const std::vector<std::uint8_t> pixels(8, 1);
  ASSERT_TRUE(push->push(mouth_frame(pixels, 5)));
  abandoned.abandon();
  EXPECT_FALSE(fs::exists(dir.path() / "abandoned" / "hmdtrack.yaml"));
  EXPECT_THROW(RecordingReader{dir.path() / "abandoned"}, Error);
  abandoned.stop();  // nothing more to do
}

TEST(Recorder, ALiveSourceLosesFramesWhenEveryBufferWaitsAndCountsThem) {
  // Not lossless, one buffer, frames pushed faster than PNGs are written: some are lost, each one counted, and
  // every frame is either written or counted.
  TempDir dir;
  RecorderOptions options;
  options.buffers = 1;
  auto source = std::make_unique<PushSource>(std::vector<SourceCamera>{{CameraRole::mouth, 640, 480, PixelFormat::gray8, 90.0}});
  PushSource* push = source.get();
  Recorder recorder(std::move(source), dir.path() / "lossy", {}, options);
  recorder.start();
  std::vector<std::uint8_t> pixels(640 * 480);
  for (std::size_t i = 0; i < pixels.size(); ++i) pixels[i] = static_cast<std::uint8_t>((i * 2654435761u) >> 13);
  for (int k = 0; k < 40; ++k) ASSERT_TRUE(push->push(mouth_frame(pixels, 1'000'000'000 + k * 1'000'000, 640, 480)));
  push->end_of_stream();
  ASSERT_TRUE(recorder.wait(30s));
  recorder.stop();
  const RecorderStats s = recorder.stats();
  EXPECT_EQ(s.frames_in, 40u);
  EXPECT_GT(s.dropped, 0u);
  EXPECT_EQ(s.written + s.dropped, 40u);
  EXPECT_EQ(RecordingReader(dir.path() / "lossy").frames(0).size(), s.written);
}

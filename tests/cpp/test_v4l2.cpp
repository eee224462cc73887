// SPDX-License-Identifier: Apache-2.0
// The V4L2 source at its system-call boundary: a fake device stands in for a camera (format
// negotiation, controls, mmap buffers, capture timestamps, re-queueing), and the real one gives a
// clear error for a device that is not there.
#include <gtest/gtest.h>

#include <linux/videodev2.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <deque>
#include <filesystem>
#include <map>
#include <mutex>
#include <thread>

#include "hmdtrack/error.hpp"
#include "hmdtrack/recorder.hpp"
#include "hmdtrack/v4l2_source.hpp"
#include "temp_dir.hpp"

using namespace hmdtrack;
using namespace std::chrono_literals;
using hmdtrack::test::TempDir;

namespace {

/// One fake camera per path: fills a queued buffer with its frame number on every poll.
class FakeV4l2 : public V4l2Device {
 public:
  std::uint32_t offered_format = V4L2_PIX_FMT_GREY;  // what S_FMT answers with
  std::map<std::uint32_t, std::int32_t> controls;
  std::uint32_t rate_denominator = 0;
  int streamons = 0, streamoffs = 0;
  // From this frame on every dequeue fails with dequeue_errno (an unplugged camera: ENODEV).
  std::uint32_t fail_from_frame = UINT32_MAX;
  int dequeue_errno = ENODEV;
  int dequeues_failed = 0;
  // From this frame on poll fails with poll_errno, poll_failures_left times (-1: every time); poll_fails counts.
  std::uint32_t poll_fail_from_frame = UINT32_MAX;
  int poll_errno = EBADF;
  int poll_failures_left = -1;
  int poll_fails = 0;

  int open(const std::string& path) override {
    if (path == "/dev/busy") return errno = EBUSY, -1;
    if (path != "/dev/video0") return errno = ENOENT, -1;
    return 3;
  }
  int close(int) override { return 0; }
  void* mmap(std::size_t length, int, off_t offset) override {
    std::lock_guard<std::mutex> lock(mutex_);
    auto& mem = memory_[offset];
    mem.assign(length, 0);
    return mem.data();
  }
  int munmap(void*, std::size_t) override { return 0; }
  int poll(int, int) override {
    std::this_thread::sleep_for(1ms);
    std::lock_guard<std::mutex> lock(mutex_);
    if (frame_ >= poll_fail_from_frame && poll_failures_left != 0) {
      if (poll_failures_left > 0) --poll_failures_left;
      return ++poll_fails, errno = poll_errno, -1;
    }
    return queued_.empty() && frame_ < fail_from_frame ? 0 : 1;  // a failed device polls ready (POLLERR)
  }
  int ioctl(int, unsigned long request, void* arg) override {
    std::lock_guard<std::mutex> lock(mutex_);
    switch (request) {
      case VIDIOC_QUERYCAP: {
        auto* cap = static_cast<v4l2_capability*>(arg);
        std::memset(cap, 0, sizeof(*cap));
        std::strcpy(reinterpret_cast<char*>(cap->card), "fake IR camera");
        cap->capabilities = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
        return 0;
      }
      case VIDIOC_S_FMT: {
        auto* f = static_cast<v4l2_format*>(arg);
        f->fmt.pix.pixelformat = offered_format;
        const std::uint32_t bytes_per_pixel = offered_format == V4L2_PIX_FMT_YUYV ? 2 : 1;
        f->fmt.pix.bytesperline = f->fmt.pix.width * bytes_per_pixel + 8;  // padded rows
        width_ = f->fmt.pix.width;
        height_ = f->fmt.pix.height;
        stride_ = f->fmt.pix.bytesperline;
        return 0;
      }
      case VIDIOC_S_PARM:
        rate_denominator = static_cast<v4l2_streamparm*>(arg)->parm.capture.timeperframe.denominator;
        return 0;
      case VIDIOC_S_CTRL: {
        auto* c = static_cast<v4l2_control*>(arg);
        controls[c->id] = c->value;
        return 0;
      }
      case VIDIOC_REQBUFS:
        count_ = static_cast<v4l2_requestbuffers*>(arg)->count;
        return 0;
      case VIDIOC_QUERYBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        b->length = stride_ * height_;
        b->m.offset = b->index * 4096 * 16;
        return 0;
      }
      case VIDIOC_QBUF:
        if (!streaming_ && streamons > 0) return errno = EINVAL, -1;
        queued_.push_back(static_cast<v4l2_buffer*>(arg)->index);
        return 0;
      case VIDIOC_DQBUF: {
        if (frame_ >= fail_from_frame) return ++dequeues_failed, errno = dequeue_errno, -1;
        if (queued_.empty()) return errno = EAGAIN, -1;
        auto* b = static_cast<v4l2_buffer*>(arg);
        b->index = queued_.front();
        queued_.pop_front();
        auto& mem = memory_[static_cast<off_t>(b->index) * 4096 * 16];
        std::memset(mem.data(), static_cast<int>(frame_ & 0xff), mem.size());
        if (offered_format == V4L2_PIX_FMT_YUYV) {  // Y = the frame number, U and V another value
          for (std::size_t i = 1; i < mem.size(); i += 2) mem[i] = static_cast<std::uint8_t>(~frame_ & 0xff);
        }
        b->sequence = frame_;
        b->bytesused = stride_ * height_;
        b->flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
        const long long t_us = 5'000'000 + static_cast<long long>(frame_) * 11'111;
        b->timestamp.tv_sec = t_us / 1'000'000;
        b->timestamp.tv_usec = t_us % 1'000'000;
        ++frame_;
        return 0;
      }
      case VIDIOC_ENUM_FMT: {
        auto* f = static_cast<v4l2_fmtdesc*>(arg);
        if (f->index > 1) return errno = EINVAL, -1;
        f->pixelformat = f->index == 0 ? V4L2_PIX_FMT_GREY : V4L2_PIX_FMT_YUYV;
        std::strcpy(reinterpret_cast<char*>(f->description), f->index == 0 ? "8-bit Greyscale" : "YUYV 4:2:2");
        return 0;
      }
      case VIDIOC_ENUM_FRAMESIZES: {
        auto* s = static_cast<v4l2_frmsizeenum*>(arg);
        if (s->index > 1) return errno = EINVAL, -1;
        s->type = V4L2_FRMSIZE_TYPE_DISCRETE;
        s->discrete.width = s->index == 0 ? 400 : 200;
        s->discrete.height = s->index == 0 ? 400 : 200;
        return 0;
      }
      case VIDIOC_STREAMON:
        ++streamons;
        streaming_ = true;
        return 0;
      case VIDIOC_STREAMOFF:
        ++streamoffs;
        streaming_ = false;
        queued_.clear();
        return 0;
      default:
        return errno = ENOTTY, -1;
    }
  }
  std::size_t queued() {
    std::lock_guard<std::mutex> lock(mutex_);
    return queued_.size();
  }

 private:
  std::mutex mutex_;
  std::map<off_t, std::vector<std::uint8_t>> memory_;
  std::deque<std::uint32_t> queued_;
  std::uint32_t width_ = 0, height_ = 0, stride_ = 0, count_ = 0, frame_ = 0;
  bool streaming_ = false;
};

V4l2Camera camera(const std::string& device) {
  V4l2Camera c;
  c.device = device;
  c.width = 64;
  c.height = 48;
  c.rate_hz = 90;
  c.exposure = 40;
  return c;
}

}  // namespace

TEST(V4l2, ClearErrorsForAbsentBusyAndRefusedCameras) {
  auto fake = std::make_shared<FakeV4l2>();
  try {
    V4l2Source({camera("/dev/video9")}, fake);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/video9: no such camera"), std::string::npos) << e.what();
  }
  EXPECT_THROW(
      {
        try {
          V4l2Source({camera("/dev/busy")}, fake);
        } catch (const Error& e) {
          EXPECT_NE(std::string(e.what()).find("busy"), std::string::npos);
          throw;
        }
      },
      Error);
  fake->offered_format = V4L2_PIX_FMT_YUYV;
  try {
    V4l2Source({camera("/dev/video0")}, fake);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("the driver offers 64x48 YUYV"), std::string::npos) << e.what();
  }
}

TEST(V4l2, TheRealSystemSaysWhenThereIsNoCamera) {
  try {
    V4l2Source({camera("/dev/hmdtrack-no-such-camera")});
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no such camera"), std::string::npos) << e.what();
  }
}

TEST(V4l2, StreamsZeroCopyFramesWithKernelTimestampsAndRequeuesThem) {
  auto fake = std::make_shared<FakeV4l2>();
  std::vector<std::pair<Timestamp, int>> seen;
  std::mutex mutex;
  {
    V4l2Source source({camera("/dev/video0")}, fake, 4);
    EXPECT_EQ(fake->rate_denominator, 90'000u);  // 1000 / 90000 s per frame
    EXPECT_EQ(fake->controls[V4L2_CID_EXPOSURE_AUTO], V4L2_EXPOSURE_MANUAL);
    EXPECT_EQ(fake->controls[V4L2_CID_EXPOSURE_ABSOLUTE], 40);
    source.start([&](FrameRef f) {
      std::lock_guard<std::mutex> lock(mutex);
      EXPECT_EQ(f->width, 64);
      EXPECT_EQ(f->stride, 72);  // the driver's padded rows
      seen.push_back({f->device_ns, f->data[0]});
      // f goes out of scope here: the buffer returns to the driver, so 4 buffers carry many frames.
    });
    for (int i = 0; i < 200; ++i) {
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (seen.size() >= 20) break;
      }
      std::this_thread::sleep_for(2ms);
    }
    source.stop();
    EXPECT_EQ(fake->streamons, 1);
    EXPECT_EQ(fake->streamoffs, 1);
    EXPECT_GE(source.stats().delivered, 20u);
  }
  ASSERT_GE(seen.size(), 20u);
  for (std::size_t i = 0; i < seen.size(); ++i) {
    EXPECT_EQ(seen[i].first, 5'000'000'000LL + static_cast<Timestamp>(i) * 11'111'000);  // the kernel's stamp
    EXPECT_EQ(seen[i].second, static_cast<int>(i & 0xff));                            // the frame's pixels
  }
}

TEST(V4l2, RecordsACameraWithItsKernelTimestampsAndWithoutTheDriversRowPadding) {
  auto fake = std::make_shared<FakeV4l2>();
  TempDir dir;
  {
    RecorderOptions options;
    options.lossless = true;  // the fake camera can wait (a loaded machine, TSan), a real one would not
    Recorder recorder(std::make_unique<V4l2Source>(std::vector<V4l2Camera>{camera("/dev/video0")}, fake, 4),
                      dir.path() / "live", {}, options);
    recorder.start();
    for (int i = 0; i < 500 && recorder.stats().written < 20; ++i) std::this_thread::sleep_for(2ms);
    recorder.stop();
    EXPECT_EQ(recorder.stats().dropped, 0u);
    EXPECT_EQ(recorder.stats().written, recorder.stats().frames_in);
  }
  const RecordingReader rec(dir.path() / "live");
  ASSERT_EQ(rec.cameras().size(), 1u);
  EXPECT_EQ(rec.cameras()[0].width, 64);
  EXPECT_EQ(rec.cameras()[0].rate_hz, 90.0);
  ASSERT_GE(rec.frames(0).size(), 20u);
  Image im;
  for (std::size_t i = 0; i < rec.frames(0).size(); ++i) {
    EXPECT_EQ(rec.frames(0)[i].timestamp, 5'000'000'000LL + static_cast<Timestamp>(i) * 11'111'000);
    rec.read_image(0, i, im);
    ASSERT_EQ(im.width(), 64);
    EXPECT_EQ(std::count(im.data(), im.data() + 64 * 48, static_cast<std::uint8_t>(i & 0xff)), 64 * 48) << i;
  }
}

TEST(V4l2, RecordsTheYPlaneOfAYuyvCamera) {
  auto fake = std::make_shared<FakeV4l2>();
  fake->offered_format = V4L2_PIX_FMT_YUYV;
  V4l2Camera yuyv = camera("/dev/video0");
  yuyv.format = PixelFormat::yuyv;
  TempDir dir;
  {
    RecorderOptions options;
    options.lossless = true;
    Recorder recorder(std::make_unique<V4l2Source>(std::vector<V4l2Camera>{yuyv}, fake, 4), dir.path() / "live",
                      {}, options);
    recorder.start();
    for (int i = 0; i < 500 && recorder.stats().written < 10; ++i) std::this_thread::sleep_for(2ms);
    recorder.stop();
  }
  const RecordingReader rec(dir.path() / "live");
  ASSERT_EQ(rec.cameras().size(), 1u);
  EXPECT_EQ(rec.cameras()[0].format, PixelFormat::gray8);  // the luma, one byte a pixel
  EXPECT_EQ(rec.cameras()[0].width, 64);
  ASSERT_GE(rec.frames(0).size(), 10u);
  Image im;
  for (std::size_t i = 0; i < rec.frames(0).size(); ++i) {
    rec.read_image(0, i, im);
    ASSERT_EQ(im.width(), 64);
    ASSERT_EQ(im.height(), 48);
    // Every pixel the frame's Y (its number), none of its U or V (the complement), no row padding.
    EXPECT_EQ(std::count(im.data(), im.data() + 64 * 48, static_cast<std::uint8_t>(i & 0xff)), 64 * 48) << i;
  }
}

TEST(V4l2, ACameraThatStopsDeliveringEndsTheSourceWithItsReason) {
  for (const int err : {ENODEV, EIO}) {  // unplugged; a driver that marked its queue failed (EIO every time)
    auto fake = std::make_shared<FakeV4l2>();
    fake->fail_from_frame = 10;
    fake->dequeue_errno = err;
    std::atomic<int> frames{0};
    V4l2Source source({camera("/dev/video0")}, fake, 4);
    source.start([&](FrameRef) { ++frames; });
    bool ended = false;
    std::string why;
    for (int i = 0; i < 2000 && !ended; ++i) {
      try {
        EXPECT_FALSE(source.finished());
        std::this_thread::sleep_for(1ms);
      } catch (const Error& e) {
        ended = true;
        why = e.what();
      }
    }
    ASSERT_TRUE(ended) << "the failed camera was never reported";
    EXPECT_EQ(frames.load(), 10);
    EXPECT_NE(why.find("/dev/video0: capture stopped: cannot dequeue a frame"), std::string::npos) << why;
    EXPECT_NE(why.find(std::strerror(err)), std::string::npos) << why;
    if (err == ENODEV) {
      EXPECT_NE(why.find("the camera is gone"), std::string::npos) << why;
      EXPECT_EQ(fake->dequeues_failed, 1);  // not retried
    } else {
      EXPECT_NE(why.find("100 times in a row"), std::string::npos) << why;
      EXPECT_EQ(fake->dequeues_failed, 100);  // retried, then given up: the thread no longer spins
    }
    EXPECT_THROW(source.finished(), Error);  // and keeps saying so
    source.stop();
  }
}

TEST(V4l2, APollInterruptedBySignalsIsRetriedAndAFailedPollEndsTheSource) {
  {  // EINTR: a signal woke poll, nothing is wrong with the camera
    auto fake = std::make_shared<FakeV4l2>();
    fake->poll_fail_from_frame = 3;
    fake->poll_errno = EINTR;
    fake->poll_failures_left = 20;
    std::atomic<int> frames{0};
    V4l2Source source({camera("/dev/video0")}, fake, 4);
    source.start([&](FrameRef) { ++frames; });
    for (int i = 0; i < 2000 && frames.load() < 10; ++i) std::this_thread::sleep_for(1ms);
    EXPECT_GE(frames.load(), 10) << "capture stopped at an interrupted poll";
    EXPECT_NO_THROW(EXPECT_FALSE(source.finished()));
    source.stop();
    EXPECT_EQ(fake->poll_fails, 20);
  }
  auto fake = std::make_shared<FakeV4l2>();  // any other error: the descriptor or the kernel failed
  fake->poll_fail_from_frame = 3;
  fake->poll_errno = ENOMEM;
  std::atomic<int> frames{0};
  V4l2Source source({camera("/dev/video0")}, fake, 4);
  source.start([&](FrameRef) { ++frames; });
  std::string why;
  for (int i = 0; i < 2000 && why.empty(); ++i) {
    try {
      source.finished();
      std::this_thread::sleep_for(1ms);
    } catch (const Error& e) {
      why = e.what();
    }
  }
  EXPECT_NE(why.find("/dev/video0: capture stopped: poll failed"), std::string::npos) << why;
  EXPECT_NE(why.find(std::strerror(ENOMEM)), std::string::npos) << why;
  EXPECT_EQ(frames.load(), 3);
  EXPECT_EQ(fake->poll_fails, 1);  // not retried
  source.stop();
}

TEST(V4l2, ARecordingOfAnUnpluggedCameraFailsWithTheCamerasError) {
  auto fake = std::make_shared<FakeV4l2>();
  fake->fail_from_frame = 5;
  TempDir dir;
  RecorderOptions options;
  options.lossless = true;
  Recorder recorder(std::make_unique<V4l2Source>(std::vector<V4l2Camera>{camera("/dev/video0")}, fake, 4),
                    dir.path() / "live", {}, options);
  recorder.start();
  try {
    recorder.wait(std::chrono::seconds(10));
    FAIL() << "the recording went on without its camera";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/video0: capture stopped"), std::string::npos) << e.what();
  }
  EXPECT_THROW(recorder.stop(), Error);  // abandoned: no hmdtrack.yaml claims a complete recording
  EXPECT_FALSE(std::filesystem::exists(dir.path() / "live" / "hmdtrack.yaml"));
}

TEST(V4l2, ListsCaptureDevicesAndWhatTheyOffer) {
  auto fake = std::make_shared<FakeV4l2>();
  const auto found = list_v4l2_devices({"/dev/video0", "/dev/video9", "/dev/busy"}, fake);
  ASSERT_EQ(found.size(), 1u);  // the absent and the busy one are left out
  EXPECT_EQ(found[0].path, "/dev/video0");
  EXPECT_EQ(found[0].card, "fake IR camera");
  ASSERT_EQ(found[0].formats.size(), 2u);
  EXPECT_EQ(found[0].formats[0].fourcc, "GREY");
  EXPECT_EQ(found[0].formats[1].description, "YUYV 4:2:2");
  EXPECT_EQ(found[0].formats[0].sizes, (std::vector<std::pair<int, int>>{{400, 400}, {200, 200}}));
}

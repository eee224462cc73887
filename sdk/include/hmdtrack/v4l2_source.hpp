// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Linux UVC/MIPI IR cameras through V4L2: mmap streaming, format negotiation, the kernel's
/// monotonic capture timestamps, frame rate and exposure controls. Frames are lent straight from the
/// driver's buffers (zero-copy) and re-queued when the pipeline lets go of them (Monado's v4l2 driver).
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hmdtrack/source.hpp"

namespace hmdtrack {

/// @brief The system calls V4L2 streaming makes, behind one narrow interface so that a fake device
/// can stand in for a camera in tests. Each returns what the system call returns and sets errno.
class V4l2Device {
 public:
  virtual ~V4l2Device() = default;
  virtual int open(const std::string& path) = 0;
  virtual int close(int fd) = 0;
  virtual int ioctl(int fd, unsigned long request, void* arg) = 0;
  virtual void* mmap(std::size_t length, int fd, off_t offset) = 0;
  virtual int munmap(void* address, std::size_t length) = 0;
  /// >0: a buffer is ready; 0: timeout; <0: error.
  virtual int poll(int fd, int timeout_ms) = 0;
};

/// The real thing: open(2), ioctl(2), mmap(2), poll(2).
std::shared_ptr<V4l2Device> system_v4l2();

/// @brief What a V4L2 capture device offers (`hmdtrack devices`).
struct V4l2DeviceInfo {
  std::string path;
  std::string card;    ///< the device's name
  std::string driver;
  std::string bus;
  struct Format {
    std::string fourcc;                         ///< e.g. GREY, Y16, YUYV, MJPG
    std::string description;
    std::vector<std::pair<int, int>> sizes;     ///< discrete frame sizes (empty: stepwise or none listed)
  };
  std::vector<Format> formats;
};

/// The streaming capture devices among `paths` (those that cannot be opened or are not capture
/// devices are left out).
std::vector<V4l2DeviceInfo> list_v4l2_devices(const std::vector<std::string>& paths,
                                              const std::shared_ptr<V4l2Device>& device = system_v4l2());

/// @brief One camera to open.
struct V4l2Camera {
  std::string device;                    ///< e.g. /dev/video0
  CameraRole role = CameraRole::mouth;
  int width = 0;
  int height = 0;
  PixelFormat format = PixelFormat::gray8;  ///< GREY, Y16 or YUYV
  double rate_hz = 90.0;
  std::optional<int> exposure;           ///< V4L2_CID_EXPOSURE_ABSOLUTE (100 µs units), manual exposure
};

/// @brief One capture thread per camera: poll, dequeue, lend the mapped buffer to the sink.
/// Construction opens every device and negotiates its format, rate and exposure, and fails with a
/// message naming the device and what went wrong (absent, busy, not a capture device, format refused).
class V4l2Source : public FrameSource {
 public:
  explicit V4l2Source(std::vector<V4l2Camera> cameras, std::shared_ptr<V4l2Device> device = system_v4l2(),
                      int buffers = 4);
  ~V4l2Source() override;
  std::vector<SourceCamera> cameras() const override;
  void start(FrameSink sink) override;
  void stop() override;
  /// False while the cameras deliver; throws Error naming the device and the system's reason once a
  /// camera's capture has stopped by itself (unplugged: ENODEV; the driver failing), so a LiveTracker
  /// or Recorder on it ends with that error instead of waiting for frames that will not come.
  bool finished() const override;
  SourceStats stats() const override;

  struct Stream;  ///< internal: one opened camera

 private:
  std::shared_ptr<V4l2Device> device_;
  std::vector<std::unique_ptr<Stream>> streams_;
  int buffers_;
};

}  // namespace hmdtrack

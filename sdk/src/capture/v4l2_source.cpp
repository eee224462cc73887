// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/v4l2_source.hpp"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <exception>
#include <thread>

#include "hmdtrack/error.hpp"
#include "util/thread_name.hpp"

namespace hmdtrack {

namespace {

class SystemV4l2 : public V4l2Device {
 public:
  int open(const std::string& path) override { return ::open(path.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC); }
  int close(int fd) override { return ::close(fd); }
  int ioctl(int fd, unsigned long request, void* arg) override {
    int r;
    do {
      r = ::ioctl(fd, request, arg);
    } while (r == -1 && errno == EINTR);
    return r;
  }
  void* mmap(std::size_t length, int fd, off_t offset) override {
    return ::mmap(nullptr, length, PROT_READ | PROT_WRITE, MAP_SHARED, fd, offset);
  }
  int munmap(void* address, std::size_t length) override { return ::munmap(address, length); }
  int poll(int fd, int timeout_ms) override {
    pollfd p{fd, POLLIN, 0};
    return ::poll(&p, 1, timeout_ms);
  }
};

std::uint32_t fourcc(PixelFormat f) {
  switch (f) {
    case PixelFormat::gray8: return V4L2_PIX_FMT_GREY;
    case PixelFormat::gray16: return V4L2_PIX_FMT_Y16;
    case PixelFormat::yuyv: return V4L2_PIX_FMT_YUYV;
  }
  return 0;
}

std::string fourcc_name(std::uint32_t f) {
  std::string s(4, ' ');
  for (int i = 0; i < 4; ++i) s[static_cast<std::size_t>(i)] = static_cast<char>((f >> (8 * i)) & 0xff);
  return s;
}

std::string why(int err) { return std::strerror(err); }

}  // namespace

std::shared_ptr<V4l2Device> system_v4l2() { return std::make_shared<SystemV4l2>(); }

std::vector<V4l2DeviceInfo> list_v4l2_devices(const std::vector<std::string>& paths,
                                              const std::shared_ptr<V4l2Device>& dev) {
  std::vector<V4l2DeviceInfo> out;
  for (const std::string& path : paths) {
    const int fd = dev->open(path);
    if (fd < 0) continue;
    v4l2_capability cap{};
    if (dev->ioctl(fd, VIDIOC_QUERYCAP, &cap) == 0) {
      const std::uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
      if ((caps & V4L2_CAP_VIDEO_CAPTURE) && (caps & V4L2_CAP_STREAMING)) {
        V4l2DeviceInfo info;
        info.path = path;
        info.card = reinterpret_cast<const char*>(cap.card);
        info.driver = reinterpret_cast<const char*>(cap.driver);
        info.bus = reinterpret_cast<const char*>(cap.bus_info);
        for (std::uint32_t i = 0; i < 64; ++i) {
          v4l2_fmtdesc fd_desc{};
          fd_desc.index = i;
          fd_desc.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
          if (dev->ioctl(fd, VIDIOC_ENUM_FMT, &fd_desc) < 0) break;
          V4l2DeviceInfo::Format f;
          f.fourcc = fourcc_name(fd_desc.pixelformat);
          f.description = reinterpret_cast<const char*>(fd_desc.description);
          for (std::uint32_t k = 0; k < 64; ++k) {
            v4l2_frmsizeenum size{};
            size.index = k;
            size.pixel_format = fd_desc.pixelformat;
            if (dev->ioctl(fd, VIDIOC_ENUM_FRAMESIZES, &size) < 0 || size.type != V4L2_FRMSIZE_TYPE_DISCRETE) break;
            f.sizes.emplace_back(static_cast<int>(size.discrete.width), static_cast<int>(size.discrete.height));
          }
          info.formats.push_back(std::move(f));
        }
        out.push_back(std::move(info));
      }
    }
    dev->close(fd);
  }
  return out;
}

struct V4l2Source::Stream {
  struct Buffer {
    Stream* stream = nullptr;
    std::uint32_t index = 0;
    void* data = nullptr;
    std::size_t length = 0;
  };
  V4l2Camera camera;
  std::shared_ptr<V4l2Device> dev;
  int fd = -1;
  int stride = 0;
  std::vector<Buffer> buffers;
  /// One record per mmap buffer: a buffer is out of the driver's queue at most once at a time, so a
  /// record is always free for it, and lending allocates nothing.
  std::unique_ptr<FramePool> records;
  std::thread thread;
  std::atomic<bool> streaming{false};
  std::atomic<std::uint64_t> delivered{0};
  /// Why the capture thread ended before stop() (the camera unplugged, its driver failing): set once,
  /// before `failed`, and read only after it.
  std::exception_ptr failure;
  std::atomic<bool> failed{false};

  void fail(const std::string& what, int err) const {
    throw Error(camera.device + ": " + what + " (" + why(err) + ")");
  }

  int xioctl(unsigned long request, void* arg) const { return dev->ioctl(fd, request, arg); }

  void open_and_configure() {
    fd = dev->open(camera.device);
    if (fd < 0) {
      const int err = errno;
      if (err == ENOENT) throw Error(camera.device + ": no such camera (the device does not exist; is it plugged in?)");
      if (err == EBUSY) throw Error(camera.device + ": the camera is busy (another program is using it)");
      if (err == EACCES) throw Error(camera.device + ": permission denied (is the user in the 'video' group?)");
      fail("cannot open the camera", err);
    }
    v4l2_capability cap{};
    if (xioctl(VIDIOC_QUERYCAP, &cap) < 0) fail("not a V4L2 device", errno);
    const std::uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
    if (!(caps & V4L2_CAP_VIDEO_CAPTURE) || !(caps & V4L2_CAP_STREAMING)) {
      throw Error(camera.device + ": '" + reinterpret_cast<const char*>(cap.card) +
                  "' is not a streaming video capture device");
    }
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    fmt.fmt.pix.width = static_cast<std::uint32_t>(camera.width);
    fmt.fmt.pix.height = static_cast<std::uint32_t>(camera.height);
    fmt.fmt.pix.pixelformat = fourcc(camera.format);
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (xioctl(VIDIOC_S_FMT, &fmt) < 0) fail("cannot set the format", errno);
    // The driver answers with what it will really deliver: it must be what was asked for.
    if (fmt.fmt.pix.pixelformat != fourcc(camera.format) || static_cast<int>(fmt.fmt.pix.width) != camera.width ||
        static_cast<int>(fmt.fmt.pix.height) != camera.height) {
      throw Error(camera.device + ": asked for " + std::to_string(camera.width) + "x" + std::to_string(camera.height) +
                  " " + fourcc_name(fourcc(camera.format)) + ", the driver offers " + std::to_string(fmt.fmt.pix.width) +
                  "x" + std::to_string(fmt.fmt.pix.height) + " " + fourcc_name(fmt.fmt.pix.pixelformat));
    }
    stride = static_cast<int>(fmt.fmt.pix.bytesperline);
    if (stride < camera.width * bytes_per_pixel(camera.format)) stride = camera.width * bytes_per_pixel(camera.format);
    v4l2_streamparm parm{};
    parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    parm.parm.capture.timeperframe.numerator = 1000;
    parm.parm.capture.timeperframe.denominator = static_cast<std::uint32_t>(std::lround(camera.rate_hz * 1000));
    if (xioctl(VIDIOC_S_PARM, &parm) < 0) fail("cannot set the frame rate " + std::to_string(camera.rate_hz) + " Hz", errno);
    if (camera.exposure) {
      v4l2_control manual{V4L2_CID_EXPOSURE_AUTO, V4L2_EXPOSURE_MANUAL};
      if (xioctl(VIDIOC_S_CTRL, &manual) < 0) fail("cannot switch to manual exposure", errno);
      v4l2_control exposure{V4L2_CID_EXPOSURE_ABSOLUTE, *camera.exposure};
      if (xioctl(VIDIOC_S_CTRL, &exposure) < 0) fail("cannot set exposure " + std::to_string(*camera.exposure), errno);
    }
  }

  void map(int count) {
    v4l2_requestbuffers req{};
    req.count = static_cast<std::uint32_t>(count);
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = V4L2_MEMORY_MMAP;
    if (xioctl(VIDIOC_REQBUFS, &req) < 0) fail("cannot get mmap buffers", errno);
    if (req.count < 2) throw Error(camera.device + ": the driver gave " + std::to_string(req.count) + " buffers (need 2)");
    buffers.resize(req.count);
    records = std::make_unique<FramePool>(req.count, 0);
    for (std::uint32_t i = 0; i < req.count; ++i) {
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = V4L2_MEMORY_MMAP;
      b.index = i;
      if (xioctl(VIDIOC_QUERYBUF, &b) < 0) fail("cannot query buffer " + std::to_string(i), errno);
      void* p = dev->mmap(b.length, fd, static_cast<off_t>(b.m.offset));
      if (p == MAP_FAILED || p == nullptr) fail("cannot map buffer " + std::to_string(i), errno);
      buffers[i] = {this, i, p, b.length};
    }
  }

  void queue(std::uint32_t index) const {
    v4l2_buffer b{};
    b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    b.memory = V4L2_MEMORY_MMAP;
    b.index = index;
    xioctl(VIDIOC_QBUF, &b);  // after STREAMOFF this fails harmlessly: the buffer is simply not reused
  }

  /// The pipeline let go of a frame: the buffer goes back to the driver.
  static void requeue(void* context) {
    auto* buf = static_cast<Buffer*>(context);
    if (buf->stream->streaming.load()) buf->stream->queue(buf->index);
  }

  /// The capture thread: frames until stop(), or until the camera fails (recorded for finished()).
  void run(const FrameSink& sink) {
    try {
      capture(sink);
    } catch (...) {
      failure = std::current_exception();
      failed.store(true);
    }
  }

  // A dequeue that fails this many times in a row with errors that are transient one at a time (EAGAIN after
  // poll said ready; EIO, "temporary problems like signal loss" by the V4L2 API's VIDIOC_DQBUF page, but also
  // what videobuf2 answers at once, poll included, for a queue its driver marked failed) is a camera that no
  // longer delivers: it ends the capture instead of spinning on the error.
  static constexpr int kTransientErrorsInARow = 100;

  void capture(const FrameSink& sink) {
    int errors_in_a_row = 0;
    while (streaming.load()) {
      const int ready = dev->poll(fd, 50);
      if (ready < 0 && errno != EINTR) fail("capture stopped: poll failed", errno);
      if (ready <= 0) continue;  // timeout (or EINTR): look at the stop flag again
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = V4L2_MEMORY_MMAP;
      if (xioctl(VIDIOC_DQBUF, &b) < 0) {
        const int err = errno;
        if (!streaming.load()) break;  // stop() raced the dequeue
        // ENODEV: the camera was unplugged; EPIPE, EINVAL and the rest: the driver stopped streaming.
        const bool transient = err == EAGAIN || err == EINTR || err == EIO;
        if (!transient || ++errors_in_a_row >= kTransientErrorsInARow) {
          fail(std::string("capture stopped: cannot dequeue a frame") +
                   (err == ENODEV ? ", the camera is gone (unplugged?)" : "") +
                   (transient ? " (" + std::to_string(errors_in_a_row) + " times in a row)" : ""),
               err);
        }
        continue;
      }
      errors_in_a_row = 0;
      if (b.index >= buffers.size()) continue;
      Frame f;
      f.host_ns = monotonic_now();
      // The kernel stamps the buffer at capture; with the monotonic flag that is our clock already.
      const Timestamp kernel = static_cast<Timestamp>(b.timestamp.tv_sec) * 1'000'000'000 + b.timestamp.tv_usec * 1000;
      f.device_ns = (b.flags & V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC) ? kernel : f.host_ns;
      if (b.flags & V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC) f.host_ns = kernel;
      f.sequence = b.sequence;
      f.role = camera.role;
      f.format = camera.format;
      f.width = camera.width;
      f.height = camera.height;
      f.stride = stride;
      f.data = static_cast<const std::uint8_t*>(buffers[b.index].data);
      if ((b.flags & V4L2_BUF_FLAG_ERROR) || b.bytesused < static_cast<std::uint32_t>(stride * camera.height)) {
        queue(b.index);  // a corrupt or short frame: give the buffer back, count nothing delivered
        continue;
      }
      FrameRef ref = records->lend(f, &Stream::requeue, &buffers[b.index]);
      if (!ref) continue;  // cannot happen (a record per buffer); the buffer went back to the driver
      sink(std::move(ref));
      delivered.fetch_add(1);
    }
  }
};

V4l2Source::V4l2Source(std::vector<V4l2Camera> cameras, std::shared_ptr<V4l2Device> device, int buffers)
    : device_(std::move(device)), buffers_(buffers) {
  if (cameras.empty()) throw Error("V4l2Source: no cameras");
  for (auto& c : cameras) {
    auto s = std::make_unique<Stream>();
    s->camera = std::move(c);
    s->dev = device_;
    s->open_and_configure();
    streams_.push_back(std::move(s));
  }
}

V4l2Source::~V4l2Source() {
  stop();
  for (auto& s : streams_) {
    for (auto& b : s->buffers) device_->munmap(b.data, b.length);
    if (s->fd >= 0) device_->close(s->fd);
  }
}

std::vector<SourceCamera> V4l2Source::cameras() const {
  std::vector<SourceCamera> out;
  for (const auto& s : streams_) out.push_back({s->camera.role, s->camera.width, s->camera.height, s->camera.format,
                                                s->camera.rate_hz});
  return out;
}

void V4l2Source::start(FrameSink sink) {
  for (auto& s : streams_) {
    if (s->buffers.empty()) s->map(buffers_);
    for (const auto& b : s->buffers) s->queue(b.index);
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (s->xioctl(VIDIOC_STREAMON, &type) < 0) s->fail("cannot start streaming", errno);
    s->streaming.store(true);
  }
  for (auto& s : streams_) {
    Stream* stream = s.get();
    stream->thread = std::thread([stream, sink] {
      detail::name_this_thread("hmdtrack-v4l2");
      stream->run(sink);
    });
  }
}

void V4l2Source::stop() {
  for (auto& s : streams_) s->streaming.store(false);
  for (auto& s : streams_) {
    if (s->thread.joinable()) {
      s->thread.join();
      int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      s->xioctl(VIDIOC_STREAMOFF, &type);
    }
  }
}

bool V4l2Source::finished() const {
  // A live camera never runs out; one that failed ends the source, and says why.
  for (const auto& s : streams_) {
    if (s->failed.load()) std::rethrow_exception(s->failure);
  }
  return false;
}

SourceStats V4l2Source::stats() const {
  SourceStats st;
  for (const auto& s : streams_) st.delivered += s->delivered.load();
  return st;
}

}  // namespace hmdtrack

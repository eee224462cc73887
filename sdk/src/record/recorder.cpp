// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/recorder.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <condition_variable>
#include <cstring>
#include <limits>
#include <mutex>
#include <string>
#include <thread>

#include "hmdtrack/error.hpp"
#include "hmdtrack/queue.hpp"
#include "hmdtrack/version.hpp"
#include "util/thread_name.hpp"

namespace hmdtrack {

namespace fs = std::filesystem;

namespace {
constexpr std::size_t kRoles = 3;  // the headset roles

std::size_t largest(const std::vector<SourceCamera>& cams) {
  std::size_t bytes = 1;
  for (const auto& c : cams) bytes = std::max(bytes, static_cast<std::size_t>(c.width) * c.height * bytes_per_pixel(c.format));
  return bytes;
}
}  // namespace

struct Recorder::Impl {
  struct Camera {
    std::size_t index = 0;  // in the writer
    std::unique_ptr<BoundedQueue<FrameRef>> queue;
    std::optional<Timestamp> last;
    std::atomic<std::uint64_t> written{0};
    std::thread thread;
  };

  std::unique_ptr<FrameSource> source;
  fs::path out;
  RecorderOptions options;
  std::vector<SourceCamera> cams;
  RecordingWriter writer;
  FramePool pool;
  std::vector<std::unique_ptr<Camera>> cameras;  // in cams' order
  std::array<int, kRoles> by_role{-1, -1, -1};

  std::atomic<std::uint64_t> frames_in{0}, dropped{0}, out_of_order{0};
  std::atomic<Timestamp> first{std::numeric_limits<Timestamp>::max()};
  // Frames taken and not yet written (a pool buffer each): lossless sinks wait on it, finished() reads it.
  mutable std::mutex flight_mutex;
  mutable std::condition_variable flight_changed;
  std::size_t in_flight = 0;

  std::mutex error_mutex;
  std::exception_ptr error;
  bool started = false;
  bool stopped = false;

  Impl(std::unique_ptr<FrameSource> s, const fs::path& o, RecordingInfo info, RecorderOptions opt)
      : source(std::move(s)), out(o), options(std::move(opt)), cams(source->cameras()),
        writer(o, with_provenance(std::move(info))), pool(std::max<std::size_t>(options.buffers, 1), largest(cams)) {
    for (const auto& c : cams) {
      if (c.role == CameraRole::rig) throw Error("Recorder: records headset cameras; the source has a rig camera");
      if (by_role[static_cast<std::size_t>(c.role)] >= 0) {
        throw Error("Recorder: the source has two " + std::string(to_string(c.role)) + " cameras");
      }
      CameraInfo described;
      described.role = c.role;
      described.width = c.width;
      described.height = c.height;
      described.format = c.format == PixelFormat::yuyv ? PixelFormat::gray8 : c.format;  // the Y plane is recorded
      described.rate_hz = c.rate_hz;
      if (options.calibration) calibrate(described, *options.calibration);
      auto cam = std::make_unique<Camera>();
      cam->index = writer.add_camera(described);
      cam->queue = std::make_unique<BoundedQueue<FrameRef>>(pool_size(), DropPolicy::block);
      by_role[static_cast<std::size_t>(c.role)] = static_cast<int>(cameras.size());
      cameras.push_back(std::move(cam));
    }
    if (cameras.empty()) throw Error("Recorder: the source has no cameras");
  }

  std::size_t pool_size() const { return std::max<std::size_t>(options.buffers, 1); }

  static RecordingInfo with_provenance(RecordingInfo info) {
    info.metadata.emplace("recorded_by", "hmdtrack record " + version());
    return info;
  }

  static void calibrate(CameraInfo& info, const HeadsetCalibration& calibration) {
    const auto it = calibration.cameras.find(info.role);
    if (it == calibration.cameras.end()) return;
    const CameraCalibration& c = it->second;
    if (c.width != info.width || c.height != info.height) {
      throw Error("Recorder: the calibration's " + std::string(to_string(info.role)) + " camera is " + std::to_string(c.width) +
                  "x" + std::to_string(c.height) + ", the source's " + std::to_string(info.width) + "x" +
                  std::to_string(info.height));
    }
    info.intrinsics = c.intrinsics;
    info.distortion = c.distortion;
    info.T_BS = c.T_head_cam;  // body = the head
  }

  void fail(std::exception_ptr e) {
    std::lock_guard<std::mutex> lock(error_mutex);
    if (!error) error = std::move(e);
  }

  // On the source's thread.
  void take(FrameRef frame) {
    frames_in.fetch_add(1);
    const auto r = static_cast<std::size_t>(frame->role);
    const int k = r < kRoles ? by_role[r] : -1;
    if (k < 0) return;  // not one of the source's cameras: no source delivers such a frame
    {
      std::unique_lock<std::mutex> lock(flight_mutex);
      if (options.lossless) {
        flight_changed.wait(lock, [&] { return in_flight < pool_size() || stopped; });
      }
      if (in_flight >= pool_size()) {
        dropped.fetch_add(1);
        return;
      }
      ++in_flight;
    }
    FrameRef copy = pool.acquire();  // in_flight < buffers: one is free
    Frame& h = copy.header();
    h.host_ns = frame->host_ns;
    h.device_ns = frame->device_ns;
    h.sequence = frame->sequence;
    h.role = frame->role;
    h.format = frame->format;
    h.width = frame->width;
    h.height = frame->height;
    const int row = frame->width * bytes_per_pixel(frame->format == PixelFormat::yuyv ? PixelFormat::gray8 : frame->format);
    const int step = frame->format == PixelFormat::yuyv ? 2 : 1;  // YUYV: every other byte is Y
    for (int y = 0; y < frame->height; ++y) {
      const std::uint8_t* src = frame->data + static_cast<std::size_t>(y) * frame->stride;
      std::uint8_t* dst = copy.mutable_data() + static_cast<std::size_t>(y) * row;
      if (step == 1) {
        std::memcpy(dst, src, static_cast<std::size_t>(row));
      } else {
        for (int x = 0; x < frame->width; ++x) dst[x] = src[2 * x];
      }
    }
    h.stride = row;
    if (frame->format == PixelFormat::yuyv) h.format = PixelFormat::gray8;
    Timestamp seen = first.load();
    while (frame->device_ns < seen && !first.compare_exchange_weak(seen, frame->device_ns)) {
    }
    frame = FrameRef();  // the source's buffer goes back before the frame waits to be written
    if (!cameras[static_cast<std::size_t>(k)]->queue->push(std::move(copy))) done_with_one();  // closed: stopping
  }

  void done_with_one() {
    {
      std::lock_guard<std::mutex> lock(flight_mutex);
      --in_flight;
    }
    flight_changed.notify_all();
  }

  // One per camera: its frames in order, each as a PNG and a row of its data.csv.
  void write(Camera& cam, const char* name) {
    detail::name_this_thread(name);
    bool failed = false;
    while (true) {
      std::optional<FrameRef> f = cam.queue->pop(std::chrono::milliseconds(100));
      if (!f) {
        if (cam.queue->closed()) break;
        continue;
      }
      const Frame& frame = **f;
      if (!failed && cam.last && frame.device_ns <= *cam.last) {
        out_of_order.fetch_add(1);
      } else if (!failed) {
        try {
          writer.write_frame(cam.index, frame.device_ns, {frame.data, frame.width, frame.height, frame.stride, frame.format});
          cam.last = frame.device_ns;
          cam.written.fetch_add(1);
        } catch (...) {
          fail(std::current_exception());
          failed = true;  // the rest is taken and let go, so that the source is never held back
        }
      }
      f.reset();  // the buffer back to the pool before it is counted free
      done_with_one();
    }
  }
};

Recorder::Recorder(std::unique_ptr<FrameSource> source, const fs::path& out, RecordingInfo info, RecorderOptions options) {
  if (!source) throw Error("Recorder: no source");
  impl_ = std::make_unique<Impl>(std::move(source), out, std::move(info), std::move(options));
}

Recorder::~Recorder() {
  try {
    stop();
  } catch (...) {
    // A destructor cannot report; stop() explicitly to see errors.
  }
}

void Recorder::start() {
  Impl& d = *impl_;
  if (d.started) throw Error("Recorder::start: already started");
  d.started = true;
  static const char* const kNames[kRoles] = {"hmd-rec-mouth", "hmd-rec-eye-l", "hmd-rec-eye-r"};
  for (std::size_t k = 0; k < d.cameras.size(); ++k) {
    Impl::Camera& cam = *d.cameras[k];
    cam.thread = std::thread([&d, &cam, name = kNames[static_cast<std::size_t>(d.cams[k].role)]] { d.write(cam, name); });
  }
  d.source->start([&d](FrameRef f) { d.take(std::move(f)); });
}

void Recorder::stop() {
  Impl& d = *impl_;
  if (d.stopped) return;
  {
    std::lock_guard<std::mutex> lock(d.flight_mutex);
    d.stopped = true;  // a lossless sink waiting for room gives up (its frame is counted as dropped)
  }
  d.flight_changed.notify_all();
  if (d.started) d.source->stop();
  for (auto& cam : d.cameras) cam->queue->close();
  for (auto& cam : d.cameras) {
    if (cam->thread.joinable()) cam->thread.join();
  }
  if (d.error) {
    d.writer.abandon();  // no hmdtrack.yaml: the recording is incomplete, and refused
    std::rethrow_exception(d.error);
  }
  const Timestamp first = d.first.load();
  if (d.options.neutral_hold && first != std::numeric_limits<Timestamp>::max()) {
    d.writer.set_metadata("neutral_hold_end_ns", std::to_string(first + d.options.neutral_hold->count()));
  } else if (!d.options.neutral_hold) {
    if (const auto end = d.source->neutral_hold_end()) d.writer.set_metadata("neutral_hold_end_ns", std::to_string(*end));
  }
  d.writer.close();
}

bool Recorder::finished() const {
  const Impl& d = *impl_;
  if (!d.source->finished()) return false;
  std::lock_guard<std::mutex> lock(d.flight_mutex);
  return d.in_flight == 0;
}

bool Recorder::wait(std::chrono::nanoseconds timeout) const {
  const Impl& d = *impl_;
  const auto until = std::chrono::steady_clock::now() + timeout;
  while (!finished()) {
    const auto now = std::chrono::steady_clock::now();
    if (now >= until) return false;
    // The source's end is not signalled: look again at least every 10 ms.
    std::unique_lock<std::mutex> lock(d.flight_mutex);
    d.flight_changed.wait_for(lock, std::min<std::chrono::nanoseconds>(until - now, std::chrono::milliseconds(10)));
  }
  return true;
}

RecorderStats Recorder::stats() const {
  const Impl& d = *impl_;
  RecorderStats s;
  s.frames_in = d.frames_in.load();
  s.dropped = d.dropped.load();
  s.out_of_order = d.out_of_order.load();
  for (const auto& cam : d.cameras) {
    s.written_by_camera.push_back(cam->written.load());
    s.written += s.written_by_camera.back();
  }
  return s;
}

FrameSource& Recorder::source() { return *impl_->source; }

const fs::path& Recorder::path() const { return impl_->out; }

}  // namespace hmdtrack

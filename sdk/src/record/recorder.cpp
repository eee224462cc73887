// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/recorder.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <condition_variable>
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
    std::atomic<std::uint64_t> written{0};
    std::thread thread;
  };

  std::unique_ptr<FrameSource> source;
  fs::path out;
  RecorderOptions options;
  std::vector<SourceCamera> cams;
  std::optional<RecordingWriter> writer;  // made once everything that can be refused has been checked
  bool made_out = false;                  // the folder did not exist before: removed again if construction fails
  FramePool pool;
  std::vector<std::unique_ptr<Camera>> cameras;  // in cams' order
  std::array<int, kRoles> by_role{-1, -1, -1};

  std::atomic<std::uint64_t> frames_in{0}, dropped{0}, out_of_order{0};
  std::atomic<Timestamp> first{std::numeric_limits<Timestamp>::max()};
  // Frames taken and not yet written (a pool buffer each): lossless sinks wait on it, finished() reads it.
  mutable std::mutex flight_mutex;
  mutable std::condition_variable flight_changed;
  std::size_t in_flight = 0;

  mutable std::mutex error_mutex;
  std::exception_ptr error;
  std::atomic<bool> failed{false};
  bool started = false;
  bool stopped = false;

  Impl(std::unique_ptr<FrameSource> s, const fs::path& o, RecordingInfo info, RecorderOptions opt)
      : source(std::move(s)), out(o), options(std::move(opt)), cams(source->cameras()),
        pool(std::max<std::size_t>(options.buffers, 1), largest(cams)) {  // its capacity: the frames in flight at most
    // Everything that can be refused is checked before the writer makes a folder.
    std::vector<CameraInfo> described;
    for (const auto& c : cams) {
      if (c.role == CameraRole::rig) throw Error("Recorder: records headset cameras; the source has a rig camera");
      if (by_role[static_cast<std::size_t>(c.role)] >= 0) {
        throw Error("Recorder: the source has two " + std::string(to_string(c.role)) + " cameras");
      }
      by_role[static_cast<std::size_t>(c.role)] = static_cast<int>(described.size());
      CameraInfo d;
      d.role = c.role;
      d.width = c.width;
      d.height = c.height;
      d.format = c.format == PixelFormat::yuyv ? PixelFormat::gray8 : c.format;  // the Y plane is recorded
      d.rate_hz = c.rate_hz;
      if (options.calibration) calibrate(d, *options.calibration);
      described.push_back(d);
    }
    if (described.empty()) throw Error("Recorder: the source has no cameras");
    made_out = !fs::exists(out);
    writer.emplace(out, with_provenance(std::move(info)));  // refuses a folder that holds a recording
    try {
      for (const auto& d : described) {
        auto cam = std::make_unique<Camera>();
        cam->index = writer->add_camera(d);
        cam->queue = std::make_unique<BoundedQueue<FrameRef>>(pool.capacity(), DropPolicy::block);
        cameras.push_back(std::move(cam));
      }
    } catch (...) {
      discard();
      throw;
    }
  }

  /// Gives up a recording that never began: abandoned, and what the writer made removed, so that the same
  /// folder can be recorded into once the cause is mended.
  void discard() {
    writer->abandon();
    std::error_code ec;
    if (made_out) {
      fs::remove_all(out, ec);
    } else {
      fs::remove_all(out / "mav0", ec);  // the writer refuses a folder with mav0/: it made this one
    }
  }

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
    failed.store(true);
  }

  void rethrow_failure() const {
    if (!failed.load()) return;
    std::lock_guard<std::mutex> lock(error_mutex);
    std::rethrow_exception(error);
  }

  // On the source's thread.
  void take(FrameRef frame) {
    frames_in.fetch_add(1);
    if (failed.load()) {  // nothing more is written: let it go at once, counted
      dropped.fetch_add(1);
      return;
    }
    const auto r = static_cast<std::size_t>(frame->role);
    const int k = r < kRoles ? by_role[r] : -1;
    const SourceCamera* declared = k >= 0 ? &cams[static_cast<std::size_t>(k)] : nullptr;
    if (declared == nullptr || frame->width != declared->width || frame->height != declared->height ||
        frame->format != declared->format) {
      // A source that breaks its own declaration (an integrator's FrameSource): nothing is read from the frame.
      fail(std::make_exception_ptr(Error("Recorder: the source delivered a " + std::to_string(frame->width) + "x" +
                                         std::to_string(frame->height) + " " + std::string(to_string(frame->format)) +
                                         " " + std::string(to_string(frame->role)) + " frame, not one of its cameras")));
      dropped.fetch_add(1);
      return;
    }
    {
      std::unique_lock<std::mutex> lock(flight_mutex);
      if (options.lossless) {
        flight_changed.wait(lock, [&] { return in_flight < pool.capacity() || stopped; });
      }
      if (in_flight >= pool.capacity()) {
        dropped.fetch_add(1);
        return;
      }
      ++in_flight;
    }
    FrameRef copy = pool.copy(*frame, /*y_plane=*/true);  // in_flight < buffers: one is free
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
    bool broken = false;  // this camera's writer failed
    while (true) {
      std::optional<FrameRef> f = cam.queue->pop(std::chrono::milliseconds(100));
      if (!f) {
        if (cam.queue->closed()) break;
        continue;
      }
      const Frame& frame = **f;
      if (broken || failed.load()) {
        dropped.fetch_add(1);  // taken and let go, so that the source is never held back; counted
      } else if (!writer->follows(cam.index, frame.device_ns)) {
        out_of_order.fetch_add(1);  // counted, where the writer would refuse it
      } else {
        try {
          writer->write_frame(cam.index, frame.device_ns, {frame.data, frame.width, frame.height, frame.stride, frame.format});
          cam.written.fetch_add(1);
          Timestamp seen = first.load();  // the first frame recorded, of any camera: where a neutral hold starts
          while (frame.device_ns < seen && !first.compare_exchange_weak(seen, frame.device_ns)) {
          }
        } catch (...) {
          fail(std::current_exception());
          broken = true;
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
  if (d.stopped) throw Error("Recorder::start: already stopped");
  d.started = true;
  static const char* const kNames[kRoles] = {"hmd-rec-mouth", "hmd-rec-eye-l", "hmd-rec-eye-r"};
  for (std::size_t k = 0; k < d.cameras.size(); ++k) {
    Impl::Camera& cam = *d.cameras[k];
    cam.thread = std::thread([&d, &cam, name = kNames[static_cast<std::size_t>(d.cams[k].role)]] { d.write(cam, name); });
  }
  try {
    d.source->start([&d](FrameRef f) { d.take(std::move(f)); });
  } catch (...) {  // the cameras did not start: nothing was recorded, and the folder is left as it was
    d.stopped = true;
    for (auto& cam : d.cameras) cam->queue->close();
    for (auto& cam : d.cameras) cam->thread.join();
    d.discard();
    throw;
  }
}

void Recorder::stop() { finish(/*keep=*/true); }

void Recorder::abandon() { finish(/*keep=*/false); }

void Recorder::finish(bool keep) {
  Impl& d = *impl_;
  if (d.stopped) return;
  {
    std::lock_guard<std::mutex> lock(d.flight_mutex);
    d.stopped = true;  // a lossless sink waiting for room gives up (its frame is counted as dropped)
  }
  d.flight_changed.notify_all();
  if (d.started) {
    d.source->stop();
    try {
      d.source->finished();  // a replay that failed says so here
    } catch (...) {
      d.fail(std::current_exception());
    }
  }
  for (auto& cam : d.cameras) cam->queue->close();
  for (auto& cam : d.cameras) {
    if (cam->thread.joinable()) cam->thread.join();
  }
  if (!keep || d.failed.load()) {
    d.writer->abandon();  // no hmdtrack.yaml: the recording is incomplete, and refused
    if (keep) d.rethrow_failure();
    return;
  }
  const Timestamp first = d.first.load();
  if (d.options.neutral_hold && first != std::numeric_limits<Timestamp>::max()) {
    d.writer->set_metadata("neutral_hold_end_ns", std::to_string(first + d.options.neutral_hold->count()));
  } else if (!d.options.neutral_hold) {
    if (const auto end = d.source->neutral_hold_end()) d.writer->set_metadata("neutral_hold_end_ns", std::to_string(*end));
  }
  d.writer->close();
}

bool Recorder::finished() const {
  const Impl& d = *impl_;
  d.rethrow_failure();
  if (!d.source->finished()) return false;
  std::lock_guard<std::mutex> lock(d.flight_mutex);
  return d.in_flight == 0;
}

bool Recorder::failed() const { return impl_->failed.load(); }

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

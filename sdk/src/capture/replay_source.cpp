// SPDX-License-Identifier: Apache-2.0
#include <algorithm>
#include <chrono>
#include <cstring>
#include <mutex>
#include <thread>

#include <time.h>

#include "hmdtrack/error.hpp"
#include "hmdtrack/image.hpp"
#include "hmdtrack/recording.hpp"
#include "hmdtrack/source.hpp"
#include "util/thread_name.hpp"

namespace hmdtrack {

Timestamp monotonic_now() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<Timestamp>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

namespace {

/// A real-time frame delivered more than this after its time counts as late (a timer's wake-up
/// alone takes tens of microseconds).
constexpr Timestamp kLateNs = 1'000'000;

void sleep_until_monotonic(Timestamp t_ns) {
  timespec ts{static_cast<time_t>(t_ns / 1'000'000'000), static_cast<long>(t_ns % 1'000'000'000)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

}  // namespace

struct ReplaySource::Impl {
  struct Entry {
    Timestamp timestamp;
    std::size_t camera;  // index into the recording's cameras
    std::size_t index;   // frame of that camera
  };

  RecordingReader reader;
  std::optional<Timestamp> hold_end;  // the recording's neutral hold
  ReplayOptions options;
  std::vector<std::size_t> headset;  // recording camera index per role order
  std::vector<Entry> order;          // every headset frame, in timestamp order
  Timestamp loop_length = 0;         // added to the timestamps on each loop
  FramePool pool;
  std::vector<Image> decoded;        // one per camera, reused
  std::vector<Image> preloaded;      // with options.preload: every entry of `order`, decoded
  std::thread thread;
  std::atomic<bool> stop{false};
  std::atomic<bool> done{false};
  std::atomic<std::uint64_t> delivered{0}, exhausted{0}, late{0}, loops{0};
  std::exception_ptr failure;

  Impl(const std::filesystem::path& root, const ReplayOptions& opts)
      : reader(root), hold_end(hmdtrack::neutral_hold_end(reader)), options(opts), pool(opts.pool_buffers, max_frame_bytes(reader)) {
    if (!(options.speed > 0)) throw Error("ReplaySource: speed must be above 0");
    for (CameraRole role : kHeadsetRoles) headset.push_back(reader.camera_for_role(role));
    double rate = 0;
    for (std::size_t cam : headset) {
      const auto& frames = reader.frames(cam);
      for (std::size_t i = 0; i < frames.size(); ++i) order.push_back({frames[i].timestamp, cam, i});
      rate = std::max(rate, reader.cameras()[cam].rate_hz);
    }
    std::stable_sort(order.begin(), order.end(), [](const Entry& a, const Entry& b) { return a.timestamp < b.timestamp; });
    if (order.empty()) throw Error(root.string() + ": the recording has no headset frames to replay");
    const auto period = static_cast<Timestamp>(1e9 / rate);
    loop_length = order.back().timestamp - order.front().timestamp + period;
    decoded.resize(reader.cameras().size());
    if (options.preload) {
      preloaded.resize(order.size());
      for (std::size_t i = 0; i < order.size(); ++i) reader.read_image(order[i].camera, order[i].index, preloaded[i]);
    }
  }

  static std::size_t max_frame_bytes(const RecordingReader& r) {
    std::size_t bytes = 1;
    for (const auto& c : r.cameras()) {
      bytes = std::max(bytes, static_cast<std::size_t>(c.width) * c.height * bytes_per_pixel(c.format));
    }
    return bytes;
  }

  void run(const FrameSink& sink) {
    try {
      const Timestamp start_host = monotonic_now();
      const Timestamp start_rec = order.front().timestamp;
      std::vector<std::uint64_t> sequence(reader.cameras().size(), 0);
      for (std::uint64_t loop = 0; !stop.load(); ++loop) {
        const Timestamp shift = static_cast<Timestamp>(loop) * loop_length;
        for (std::size_t n = 0; n < order.size(); ++n) {
          const Entry& e = order[n];
          if (stop.load()) break;
          const CameraInfo& cam = reader.cameras()[e.camera];
          const Image* image = options.preload ? &preloaded[n] : nullptr;
          if (image == nullptr) {
            reader.read_image(e.camera, e.index, decoded[e.camera]);
            image = &decoded[e.camera];
          }
          const Timestamp recorded = e.timestamp + shift;
          if (options.realtime) {
            const auto due = start_host + static_cast<Timestamp>(static_cast<double>(recorded - start_rec) / options.speed);
            if (monotonic_now() > due + kLateNs) {
              late.fetch_add(1);
            } else {
              sleep_until_monotonic(due);
            }
          }
          const Timestamp host = monotonic_now();
          FrameRef frame = pool.acquire();
          while (!frame && !options.realtime && !stop.load()) {  // deterministic: the consumer's pace
            std::this_thread::sleep_for(std::chrono::microseconds(100));
            frame = pool.acquire();
          }
          if (!frame) {  // the consumer still holds every buffer: a live camera would lose this frame too
            exhausted.fetch_add(1);
            ++sequence[e.camera];
            continue;
          }
          Frame& h = frame.header();
          h.host_ns = host;
          h.device_ns = recorded;
          h.sequence = sequence[e.camera]++;
          h.role = cam.role;
          h.format = cam.format;
          h.width = cam.width;
          h.height = cam.height;
          h.stride = cam.width * bytes_per_pixel(cam.format);
          std::memcpy(frame.mutable_data(), image->data(), image->size_bytes());
          sink(std::move(frame));
          delivered.fetch_add(1);
        }
        if (!options.loop) break;
        loops.fetch_add(1);
      }
    } catch (...) {
      failure = std::current_exception();
    }
    done.store(true);
  }
};

ReplaySource::ReplaySource(const std::filesystem::path& recording, const ReplayOptions& options)
    : impl_(std::make_unique<Impl>(recording, options)) {}

ReplaySource::~ReplaySource() { stop(); }

std::optional<Timestamp> ReplaySource::neutral_hold_end() const { return impl_->hold_end; }

const RecordingReader& ReplaySource::recording() const { return impl_->reader; }

std::vector<SourceCamera> ReplaySource::cameras() const {
  std::vector<SourceCamera> out;
  for (std::size_t cam : impl_->headset) {
    const CameraInfo& c = impl_->reader.cameras()[cam];
    out.push_back({c.role, c.width, c.height, c.format, c.rate_hz});
  }
  return out;
}

void ReplaySource::start(FrameSink sink) {
  if (impl_->thread.joinable()) throw Error("ReplaySource: already started");
  impl_->stop.store(false);
  impl_->thread = std::thread([this, sink = std::move(sink)] {
    detail::name_this_thread("hmdtrack-replay");
    impl_->run(sink);
  });
}

void ReplaySource::stop() {
  impl_->stop.store(true);
  if (impl_->thread.joinable()) impl_->thread.join();
}

bool ReplaySource::finished() const {
  if (impl_->done.load() && impl_->failure) std::rethrow_exception(impl_->failure);
  return impl_->done.load();
}

SourceStats ReplaySource::stats() const {
  return {impl_->delivered.load(), impl_->exhausted.load(), impl_->late.load(), impl_->loops.load()};
}

}  // namespace hmdtrack

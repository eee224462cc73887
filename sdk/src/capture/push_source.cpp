// SPDX-License-Identifier: Apache-2.0
#include <algorithm>
#include <thread>

#include "hmdtrack/error.hpp"
#include "hmdtrack/source.hpp"

namespace hmdtrack {

namespace {
std::size_t largest(const std::vector<SourceCamera>& cams) {
  std::size_t bytes = 1;
  for (const auto& c : cams) bytes = std::max(bytes, static_cast<std::size_t>(c.width) * c.height * bytes_per_pixel(c.format));
  return bytes;
}
}  // namespace

PushSource::PushSource(std::vector<SourceCamera> cameras, std::size_t pool_buffers)
    : cameras_(std::move(cameras)), pool_(pool_buffers, largest(cameras_)), lent_(pool_buffers, 0) {
  for (const auto& c : cameras_) {
    if (c.width <= 0 || c.height <= 0) throw Error("PushSource: camera " + std::string(to_string(c.role)) + " has no size");
  }
}

PushSource::~PushSource() { stop(); }

std::vector<SourceCamera> PushSource::cameras() const { return cameras_; }

void PushSource::start(FrameSink sink) {
  sink_ = std::move(sink);
  running_.store(true);
}

// A push counts itself before it looks at running_ and ended_, and stop() and end_of_stream() set those before
// anyone reads the count (all sequentially consistent): a push that stop() or finished() does not wait for sees
// the flag and delivers nothing, and the frame of one finished() waits for is in the capture queue by the time
// the count drops.
void PushSource::stop() {
  running_.store(false);
  // FrameSource's contract: no sink call runs once stop() has returned. A push blocked in the sink by a full
  // queue returns once the queue is closed, which LiveTracker::stop() does first.
  while (pushing_.load() != 0) std::this_thread::yield();
}

void PushSource::end_of_stream() { ended_.store(true); }

bool PushSource::begin_push() {
  pushing_.fetch_add(1);
  if (running_.load() && !ended_.load()) return true;
  pushing_.fetch_sub(1);
  return false;
}

namespace {
struct PushRunning {
  std::atomic<int>& pushing;
  ~PushRunning() { pushing.fetch_sub(1); }
};
}  // namespace

bool PushSource::finished() const { return ended_.load() && pushing_.load() == 0; }

SourceStats PushSource::stats() const { return {delivered_.load(), pool_.exhausted() + lent_.exhausted(), 0, 0}; }

const SourceCamera& PushSource::camera(CameraRole role) const {
  for (const auto& c : cameras_) {
    if (c.role == role) return c;
  }
  throw Error("PushSource: no camera with role '" + std::string(to_string(role)) + "' was declared");
}

void PushSource::check(const Frame& frame, const char* what) const {
  const SourceCamera& cam = camera(frame.role);
  const std::string role(to_string(frame.role));
  if (frame.width != cam.width || frame.height != cam.height || frame.format != cam.format) {
    throw Error(std::string(what) + ": " + role + ": frame is " + std::to_string(frame.width) + "x" +
                std::to_string(frame.height) + " " + std::string(to_string(frame.format)) + ", declared " +
                std::to_string(cam.width) + "x" + std::to_string(cam.height) + " " + std::string(to_string(cam.format)));
  }
  const int row = cam.width * bytes_per_pixel(cam.format);
  if (frame.data == nullptr) throw Error(std::string(what) + ": " + role + ": no image data");
  if (frame.stride < row) {
    throw Error(std::string(what) + ": " + role + ": stride " + std::to_string(frame.stride) + " is less than a row of " +
                std::to_string(row) + " bytes");
  }
}

bool PushSource::push(const Frame& frame) {
  check(frame, "PushSource::push");
  if (!begin_push()) return false;
  const PushRunning running{pushing_};
  FrameRef ref = pool_.copy(frame);
  if (!ref) return false;  // counted by the pool
  Frame& h = ref.header();
  if (h.host_ns == 0) h.host_ns = monotonic_now();
  h.sequence = sequence_.fetch_add(1);
  sink_(std::move(ref));
  delivered_.fetch_add(1);
  return true;
}

bool PushSource::push_lent(const Frame& frame, void (*release)(void*), void* context) {
  try {
    check(frame, "PushSource::push_lent");
  } catch (...) {
    if (release != nullptr) release(context);
    throw;
  }
  if (!begin_push()) {
    if (release != nullptr) release(context);
    return false;
  }
  const PushRunning running{pushing_};
  FrameRef ref = lent_.lend(frame, release, context);
  if (!ref) return false;  // every record in use: released, and counted by the pool
  if (ref.header().host_ns == 0) ref.header().host_ns = monotonic_now();
  ref.header().sequence = sequence_.fetch_add(1);  // one count for the source's frames, copied or lent
  sink_(std::move(ref));
  delivered_.fetch_add(1);
  return true;
}

}  // namespace hmdtrack

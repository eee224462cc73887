// SPDX-License-Identifier: Apache-2.0
// The C ABI (hmdtrack/hmdtrack.h) over the C++ API: opaque handles, statuses and a per-thread message. No
// exception leaves this file; every entry point runs its body through guarded().
#include "hmdtrack/hmdtrack.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <exception>
#include <map>
#include <memory>
#include <new>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "hmdtrack/encoder.hpp"
#include "hmdtrack/error.hpp"
#include "hmdtrack/headset_calibration.hpp"
#include "hmdtrack/live_tracker.hpp"
#include "hmdtrack/source.hpp"
#include "hmdtrack/tracker.hpp"
#include "hmdtrack/v4l2_source.hpp"

struct hmdtrack_replay {
  std::unique_ptr<hmdtrack::Tracker> tracker;
  hmdtrack::TrackResult work;  // next()'s; its vectors keep their capacity, so a step allocates nothing
  float min_confidence = 0.0f;
  std::uint64_t sequence = 0;
};

struct hmdtrack_live {
  std::unique_ptr<hmdtrack::LiveTracker> tracker;
  hmdtrack::PushSource* push = nullptr;  // the tracker's source when frames are pushed (owned by the tracker)
  std::vector<hmdtrack::SourceCamera> cameras;  // what push() was declared with, by role
  hmdtrack_result_callback callback = nullptr;
  void* user_data = nullptr;
  bool started = false;
  bool stopped = false;
};

namespace {

using hmdtrack::CameraRole;

thread_local std::string t_last_error;
thread_local const hmdtrack_live* t_delivering = nullptr;  // the handle whose result callback this thread is in
thread_local const char* t_fallback = nullptr;  // when even the message could not be allocated

/// This thread's message: "FUNCTION: WHAT". Never throws (out of memory, a static message instead).
void set_error(const char* function, const char* what) noexcept {
  try {
    t_last_error.assign(function).append(": ").append(what);
    t_fallback = nullptr;
  } catch (...) {
    t_fallback = "hmdtrack: out of memory while reporting an error";
  }
}

/// The sizes of ABI 1's structs: what a caller built against this header passes as struct_size. A later release
/// that appends fields keeps accepting these (and reads only what they cover).
constexpr std::size_t kOptionsSizeV1 = offsetof(hmdtrack_options, reserved0) + sizeof(std::int32_t);
constexpr std::size_t kResultSizeV1 = offsetof(hmdtrack_result, reserved0) + sizeof(std::int32_t);
constexpr std::size_t kStatsSizeV1 = offsetof(hmdtrack_live_stats, encode_ns) + sizeof(std::uint64_t);
/// hmdtrack_live_stats grown by out_of_order, flushed and late.
constexpr std::size_t kStatsSizeWithSync = offsetof(hmdtrack_live_stats, late) + sizeof(std::uint64_t);
static_assert(kOptionsSizeV1 == sizeof(hmdtrack_options) && kResultSizeV1 == sizeof(hmdtrack_result) &&
                  kStatsSizeWithSync == sizeof(hmdtrack_live_stats) &&
                  kStatsSizeV1 == offsetof(hmdtrack_live_stats, out_of_order),
              "the structs end on their last field: no padding a later field could hide in");

/// The longest single wait of next(): a longer timeout is waited in such slices (a deadline of now + INT64_MAX ns
/// would overflow the clock).
constexpr std::chrono::nanoseconds kWaitSlice = std::chrono::hours(1);

/// An error this layer finds itself, with the status it maps to.
struct CError {
  hmdtrack_status status;
  std::string message;
};

[[noreturn]] void invalid(std::string message) { throw CError{HMDTRACK_ERROR_INVALID_ARGUMENT, std::move(message)}; }

template <class T>
T* require(T* p, const char* what) {
  if (p == nullptr) invalid(std::string(what) + " is NULL");
  return p;
}

/// Runs `body` (returning hmdtrack_status); any exception becomes a status and this thread's message, prefixed
/// with the function's name.
template <class Body>
hmdtrack_status guarded(const char* function, Body&& body) noexcept {
  try {
    return body();
  } catch (const CError& e) {
    set_error(function, e.message.c_str());
    return e.status;
  } catch (const hmdtrack::Error& e) {
    set_error(function, e.what());
    return HMDTRACK_ERROR;
  } catch (const std::bad_alloc&) {
    set_error(function, "out of memory");
    return HMDTRACK_ERROR_INTERNAL;
  } catch (const std::exception& e) {
    set_error(function, e.what());
    return HMDTRACK_ERROR_INTERNAL;
  } catch (...) {
    set_error(function, "an unknown exception");
    return HMDTRACK_ERROR_INTERNAL;
  }
}

/// `what`: the argument or field that holds it, for the message.
CameraRole role_of(std::int32_t role, const std::string& what = "role") {
  switch (role) {
    case HMDTRACK_ROLE_MOUTH: return CameraRole::mouth;
    case HMDTRACK_ROLE_EYE_LEFT: return CameraRole::eye_left;
    case HMDTRACK_ROLE_EYE_RIGHT: return CameraRole::eye_right;
    default: break;
  }
  invalid(what + " is " + std::to_string(static_cast<long long>(role)) +
          ", not a headset camera (0 mouth, 1 eye_left, 2 eye_right)");
}

hmdtrack::PixelFormat format_of(std::int32_t format, const std::string& what = "format") {
  switch (format) {
    case HMDTRACK_FORMAT_GRAY8: return hmdtrack::PixelFormat::gray8;
    case HMDTRACK_FORMAT_GRAY16: return hmdtrack::PixelFormat::gray16;
    case HMDTRACK_FORMAT_YUYV: return hmdtrack::PixelFormat::yuyv;
    default: break;
  }
  invalid(what + " is " + std::to_string(static_cast<long long>(format)) +
          ", not a pixel format (0 gray8, 1 gray16, 2 yuyv)");
}

void check_size(std::size_t struct_size, std::size_t needed, const char* what) {
  if (struct_size < needed) {
    invalid(std::string(what) + ".struct_size is " + std::to_string(struct_size) + ", expected at least " +
            std::to_string(needed) + " (set it to sizeof(" + what + "))");
  }
}

/// The options of ABI 1, or the defaults for NULL.
struct Options {
  hmdtrack::EncoderOptions encoder;
  std::map<CameraRole, hmdtrack::CropBox> crops;
  float min_confidence = 0.05f;
  int inference_cpu = hmdtrack::kAutoCpu;
  bool lossless = false;
};

Options read_options(const hmdtrack_options* o) {
  Options out;
  if (o == nullptr) return out;
  check_size(o->struct_size, kOptionsSizeV1, "hmdtrack_options");
  if (o->intra_op_threads < 0) invalid("hmdtrack_options.intra_op_threads is " + std::to_string(o->intra_op_threads) + ", expected ≥ 0");
  if (!std::isfinite(o->min_confidence) || o->min_confidence < 0.0f || o->min_confidence > 1.0f) {
    invalid("hmdtrack_options.min_confidence is " + std::to_string(o->min_confidence) + ", expected within [0, 1]");
  }
  if (o->inference_cpu < hmdtrack::kAutoCpu) {
    invalid("hmdtrack_options.inference_cpu is " + std::to_string(o->inference_cpu) +
            ", expected HMDTRACK_AUTO_CPU, HMDTRACK_ANY_CPU or a CPU number");
  }
  out.encoder.int8 = o->int8 != 0;
  out.encoder.intra_op_threads = o->intra_op_threads;
  if (o->calibration != nullptr) {
    try {
      out.crops = hmdtrack::HeadsetCalibration::load(o->calibration).crops();
    } catch (const hmdtrack::Error& e) {  // the file's own error (HMDTRACK_ERROR), said to be the option's
      throw hmdtrack::Error(std::string("hmdtrack_options.calibration: ") + e.what());
    }
  }
  out.min_confidence = o->min_confidence;
  out.inference_cpu = o->inference_cpu;
  out.lossless = o->lossless != 0;
  return out;
}

hmdtrack::LiveTrackerOptions live_options(const Options& o) {
  hmdtrack::LiveTrackerOptions out;
  out.encoder = o.encoder;
  out.crops = o.crops;
  out.min_confidence = o.min_confidence;
  out.inference_cpu = o.inference_cpu;
  out.capture_policy = o.lossless ? hmdtrack::DropPolicy::block : hmdtrack::DropPolicy::drop_oldest;
  return out;
}

/// Fails, writing nothing, unless `r` can take a code of these dimensions.
void check_result(const hmdtrack_result* r, int z_dim, int y_dim) {
  require(r, "result");
  check_size(r->struct_size, kResultSizeV1, "hmdtrack_result");
  if (r->z == nullptr) invalid("result.z is NULL (a buffer of at least z_dim floats is required)");
  auto small = [](const char* field, std::uint32_t capacity, int dim) {
    if (capacity < static_cast<std::uint32_t>(dim)) {
      throw CError{HMDTRACK_ERROR_BUFFER_TOO_SMALL, std::string("result.") + field + "_capacity is " + std::to_string(capacity) +
                                                        ", the model's code has " + std::to_string(dim)};
    }
  };
  small("z", r->z_capacity, z_dim);
  if (r->y != nullptr) small("y", r->y_capacity, y_dim);
  if (r->log_sigma != nullptr) small("log_sigma", r->log_sigma_capacity, y_dim);
}

struct Codes {
  const float* z;
  const float* y;
  const float* log_sigma;
  int z_dim;
  int y_dim;
};

void copy_codes(hmdtrack_result* r, const Codes& c) {
  std::copy(c.z, c.z + c.z_dim, r->z);
  if (r->y != nullptr) std::copy(c.y, c.y + c.y_dim, r->y);
  if (r->log_sigma != nullptr) std::copy(c.log_sigma, c.log_sigma + c.y_dim, r->log_sigma);
  r->z_dim = static_cast<std::uint32_t>(c.z_dim);
  r->y_dim = static_cast<std::uint32_t>(c.y_dim);
}

/// Every field of a live result but the codes' buffers.
void copy_live_fields(const hmdtrack::LiveResult& in, hmdtrack_result* r) {
  r->z_dim = static_cast<std::uint32_t>(in.z_dim);
  r->y_dim = static_cast<std::uint32_t>(in.y_dim);
  r->sequence = in.sequence;
  r->timestamp_ns = in.timestamp;
  for (int k = 0; k < 3; ++k) {
    r->frame_timestamp_ns[k] = in.frame_timestamps[static_cast<std::size_t>(k)];
    r->skew_ns[k] = in.skew_ns[static_cast<std::size_t>(k)];
  }
  r->host_capture_ns = in.host_capture_ns;
  r->host_done_ns = in.host_done_ns;
  r->latency_ns = in.latency_ns;
  r->confidence = in.confidence;
  r->is_valid = in.is_valid ? 1 : 0;
  r->neutral_hold = in.neutral_hold ? 1 : 0;
  r->reserved0 = 0;
}

void write_live(const hmdtrack::LiveResult& in, hmdtrack_result* r) {
  copy_live_fields(in, r);
  copy_codes(r, {in.z.data(), in.y.data(), in.log_sigma.data(), in.z_dim, in.y_dim});
}

/// The three headset cameras a live tracker is created with, checked (`*out` cleared first): each a headset role
/// once, a positive size and rate, a known format. The camera structs of push and V4L2 share these fields.
template <class Camera>
std::vector<Camera> headset_cameras(const Camera* cameras, std::size_t count, const char* model, hmdtrack_live** out) {
  require(out, "out");
  *out = nullptr;
  require(cameras, "cameras");
  require(model, "model");
  if (count != 3) invalid("count is " + std::to_string(count) + ", expected the 3 headset cameras");
  std::vector<CameraRole> seen;
  for (std::size_t i = 0; i < count; ++i) {
    const Camera& c = cameras[i];
    const CameraRole role = role_of(c.role, "cameras[" + std::to_string(i) + "].role");
    format_of(c.format, "cameras[" + std::to_string(i) + "].format");
    if (std::find(seen.begin(), seen.end(), role) != seen.end()) {
      invalid("cameras[" + std::to_string(i) + "]: role '" + std::string(hmdtrack::to_string(role)) + "' twice");
    }
    seen.push_back(role);
    if (c.width <= 0 || c.height <= 0 || !(c.rate_hz > 0) || !std::isfinite(c.rate_hz)) {
      invalid("cameras[" + std::to_string(i) + "]: " + std::to_string(c.width) + "x" + std::to_string(c.height) + " at " +
              std::to_string(c.rate_hz) + " Hz, expected a positive size and rate");
    }
    format_of(c.format);
  }
  return std::vector<Camera>(cameras, cameras + count);
}

hmdtrack_live* make_live(std::unique_ptr<hmdtrack::FrameSource> source, const char* model, const Options& options) {
  auto live = std::make_unique<hmdtrack_live>();
  live->push = dynamic_cast<hmdtrack::PushSource*>(source.get());
  if (live->push != nullptr) live->cameras = live->push->cameras();
  live->tracker = std::make_unique<hmdtrack::LiveTracker>(std::move(source), model, live_options(options));
  return live.release();
}

const hmdtrack::SourceCamera& declared(const hmdtrack_live* live, CameraRole role) {
  for (const auto& c : live->cameras) {
    if (c.role == role) return c;
  }
  invalid("no camera with role '" + std::string(hmdtrack::to_string(role)) + "' was declared");
}

/// The frame of camera `c` a push hands over, once its memory is seen to hold the camera's image: `size` bytes
/// cover its rows of `stride`.
hmdtrack::Frame pushed_frame(const hmdtrack::SourceCamera& c, const void* data, std::size_t size, std::int32_t stride,
                             std::int64_t device_ns, std::int64_t host_ns) {
  require(data, "data");
  const std::size_t row = static_cast<std::size_t>(c.width) * static_cast<std::size_t>(hmdtrack::bytes_per_pixel(c.format));
  if (stride < 0 || static_cast<std::size_t>(stride) < row) {
    throw CError{HMDTRACK_ERROR, std::string(hmdtrack::to_string(c.role)) + ": stride " + std::to_string(stride) +
                                     " is less than a row of " + std::to_string(row) + " bytes"};
  }
  const std::size_t needed = static_cast<std::size_t>(c.height - 1) * static_cast<std::size_t>(stride) + row;
  if (size < needed) {
    throw CError{HMDTRACK_ERROR, std::string(hmdtrack::to_string(c.role)) + ": " + std::to_string(size) + " bytes, a " +
                                     std::to_string(c.width) + "x" + std::to_string(c.height) + " " +
                                     std::string(hmdtrack::to_string(c.format)) + " frame with rows of " +
                                     std::to_string(stride) + " bytes needs " + std::to_string(needed)};
  }
  hmdtrack::Frame f;
  f.role = c.role;
  f.format = c.format;
  f.width = c.width;
  f.height = c.height;
  f.stride = stride;
  f.data = static_cast<const std::uint8_t*>(data);
  f.device_ns = device_ns;
  f.host_ns = host_ns;
  return f;
}

hmdtrack::PushSource& push_source(hmdtrack_live* live) {
  if (live->push == nullptr) {
    throw CError{HMDTRACK_ERROR_STATE, "this tracker's frames come from its cameras or a recording, not from push()"};
  }
  return *live->push;
}

}  // namespace

extern "C" {

uint32_t hmdtrack_abi_version(void) { return HMDTRACK_ABI_VERSION; }

const char* hmdtrack_version(void) { return HMDTRACK_VERSION; }

const char* hmdtrack_last_error(void) { return t_fallback != nullptr ? t_fallback : t_last_error.c_str(); }

const char* hmdtrack_status_name(hmdtrack_status status) {
  switch (status) {
    case HMDTRACK_OK: return "HMDTRACK_OK";
    case HMDTRACK_END: return "HMDTRACK_END";
    case HMDTRACK_TIMEOUT: return "HMDTRACK_TIMEOUT";
    case HMDTRACK_NONE_YET: return "HMDTRACK_NONE_YET";
    case HMDTRACK_NOT_DELIVERED: return "HMDTRACK_NOT_DELIVERED";
    case HMDTRACK_ERROR_INVALID_ARGUMENT: return "HMDTRACK_ERROR_INVALID_ARGUMENT";
    case HMDTRACK_ERROR: return "HMDTRACK_ERROR";
    case HMDTRACK_ERROR_BUFFER_TOO_SMALL: return "HMDTRACK_ERROR_BUFFER_TOO_SMALL";
    case HMDTRACK_ERROR_STATE: return "HMDTRACK_ERROR_STATE";
    case HMDTRACK_ERROR_INTERNAL: return "HMDTRACK_ERROR_INTERNAL";
    default: return "unknown status";
  }
}

void hmdtrack_options_init(hmdtrack_options* options, size_t struct_size) {
  if (options == nullptr || struct_size < sizeof(options->struct_size)) return;
  // The fields the caller's struct has room for: a later release's struct only grows at its end.
  hmdtrack_options d{};
  d.struct_size = struct_size;
  d.min_confidence = hmdtrack::LiveTrackerOptions{}.min_confidence;
  d.inference_cpu = HMDTRACK_AUTO_CPU;
  const std::size_t n = std::min(struct_size, sizeof(hmdtrack_options));
  std::memcpy(options, &d, n);
}

hmdtrack_status hmdtrack_replay_open(const char* recording, const char* model, const hmdtrack_options* options,
                                     hmdtrack_replay** out) {
  return guarded(__func__, [&] {
    require(out, "out");
    *out = nullptr;
    require(recording, "recording");
    require(model, "model");
    const Options o = read_options(options);
    auto replay = std::make_unique<hmdtrack_replay>();
    hmdtrack::TrackerOptions to;
    to.encoder = o.encoder;
    to.crops = o.crops;
    replay->tracker = std::make_unique<hmdtrack::Tracker>(recording, model, to);
    replay->min_confidence = o.min_confidence;
    *out = replay.release();
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_replay_next(hmdtrack_replay* replay, hmdtrack_result* result) {
  return guarded(__func__, [&] {
    require(replay, "replay");
    const auto& m = replay->tracker->manifest();
    check_result(result, m.z_dim, m.y_dim);
    hmdtrack::TrackResult& w = replay->work;
    if (!replay->tracker->next(w)) return HMDTRACK_END;
    const int ny = static_cast<int>(w.y.size());
    bool finite = true;
    for (float v : w.y) finite = finite && std::isfinite(v);
    for (float v : w.z) finite = finite && std::isfinite(v);
    copy_codes(result, {w.z.data(), w.y.data(), w.log_sigma.data(), static_cast<int>(w.z.size()), ny});
    result->sequence = replay->sequence++;
    result->timestamp_ns = w.timestamp;
    for (int k = 0; k < 3; ++k) {
      result->frame_timestamp_ns[k] = w.frame_timestamps[static_cast<std::size_t>(k)];
      result->skew_ns[k] = w.skew_ns[static_cast<std::size_t>(k)];
    }
    result->host_capture_ns = result->host_done_ns = result->latency_ns = 0;
    result->confidence = hmdtrack::posterior_confidence(w.log_sigma.data(), ny);
    result->is_valid = finite && std::isfinite(result->confidence) && result->confidence >= replay->min_confidence;
    result->neutral_hold = w.neutral_hold ? 1 : 0;
    result->reserved0 = 0;
    return HMDTRACK_OK;
  });
}

uint32_t hmdtrack_replay_z_dim(const hmdtrack_replay* replay) {
  return replay == nullptr ? 0 : static_cast<uint32_t>(replay->tracker->manifest().z_dim);
}

uint32_t hmdtrack_replay_y_dim(const hmdtrack_replay* replay) {
  return replay == nullptr ? 0 : static_cast<uint32_t>(replay->tracker->manifest().y_dim);
}

void hmdtrack_replay_close(hmdtrack_replay* replay) { delete replay; }

hmdtrack_status hmdtrack_live_create_push(const hmdtrack_camera* cameras, size_t count, const char* model,
                                          const hmdtrack_options* options, hmdtrack_live** out) {
  return guarded(__func__, [&] {
    std::vector<hmdtrack::SourceCamera> cams;
    for (const hmdtrack_camera& c : headset_cameras(cameras, count, model, out)) {
      cams.push_back({role_of(c.role), c.width, c.height, format_of(c.format), c.rate_hz});
    }
    *out = make_live(std::make_unique<hmdtrack::PushSource>(std::move(cams)), model, read_options(options));
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_live_create_v4l2(const hmdtrack_v4l2_camera* cameras, size_t count, const char* model,
                                          const hmdtrack_options* options, hmdtrack_live** out) {
  return guarded(__func__, [&] {
    std::vector<hmdtrack::V4l2Camera> cams;
    std::size_t i = 0;
    for (const hmdtrack_v4l2_camera& c : headset_cameras(cameras, count, model, out)) {
      if (c.device == nullptr) invalid("cameras[" + std::to_string(i) + "].device is NULL");
      hmdtrack::V4l2Camera v;
      v.device = c.device;
      v.role = role_of(c.role);
      v.width = c.width;
      v.height = c.height;
      v.format = format_of(c.format);
      v.rate_hz = c.rate_hz;
      if (c.exposure >= 0) v.exposure = c.exposure;
      cams.push_back(std::move(v));
      ++i;
    }
    *out = make_live(std::make_unique<hmdtrack::V4l2Source>(std::move(cams)), model, read_options(options));
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_live_create_replay(const char* recording, int32_t realtime, double speed, const char* model,
                                            const hmdtrack_options* options, hmdtrack_live** out) {
  return guarded(__func__, [&] {
    require(out, "out");
    *out = nullptr;
    require(recording, "recording");
    require(model, "model");
    if (realtime != 0 && !(speed > 0 && std::isfinite(speed))) {
      invalid("speed is " + std::to_string(speed) + ", expected a positive factor");
    }
    Options o = read_options(options);
    if (realtime == 0) o.lossless = true;  // deterministic: every frame (the replay source waits for the pipeline)
    hmdtrack::ReplayOptions ro;
    ro.realtime = realtime != 0;
    ro.speed = realtime != 0 ? speed : 1.0;
    *out = make_live(std::make_unique<hmdtrack::ReplaySource>(recording, ro), model, o);
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_live_on_result(hmdtrack_live* live, hmdtrack_result_callback callback, void* user_data) {
  return guarded(__func__, [&] {
    require(live, "live");
    if (live->started) throw CError{HMDTRACK_ERROR_STATE, "the callback is set before start()"};
    live->callback = callback;
    live->user_data = user_data;
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_live_start(hmdtrack_live* live) {
  return guarded(__func__, [&] {
    require(live, "live");
    if (live->stopped) throw CError{HMDTRACK_ERROR_STATE, "stopped; a handle starts once (create a new one)"};
    if (live->started) throw CError{HMDTRACK_ERROR_STATE, "already started"};
    if (live->callback != nullptr) {
      // The result handed over points at the pipeline's own result (valid during the call): no copy per frame.
      live->tracker->on_result([live, callback = live->callback, user = live->user_data](const hmdtrack::LiveResult& in) {
        hmdtrack_result r{};
        r.struct_size = sizeof r;
        r.z = const_cast<float*>(in.z.data());
        r.y = const_cast<float*>(in.y.data());
        r.log_sigma = const_cast<float*>(in.log_sigma.data());
        r.z_capacity = static_cast<std::uint32_t>(in.z_dim);
        r.y_capacity = r.log_sigma_capacity = static_cast<std::uint32_t>(in.y_dim);
        copy_live_fields(in, &r);
        t_delivering = live;  // (a C callback does not throw)
        callback(&r, user);
        t_delivering = nullptr;
      });
    }
    live->tracker->start();
    live->started = true;
    return HMDTRACK_OK;
  });
}

/// Refuses a call that would wait for the pipeline thread from that thread: the handle's own result callback.
void not_from_own_callback(const hmdtrack_live* live) {
  if (t_delivering == live) {
    throw CError{HMDTRACK_ERROR_STATE, "called from this handle's own result callback, on the pipeline thread it would "
                                       "have to wait for: call it from another thread"};
  }
}

hmdtrack_status hmdtrack_live_stop(hmdtrack_live* live) {
  return guarded(__func__, [&] {
    not_from_own_callback(require(live, "live"));
    live->tracker->stop();
    live->stopped = true;
    return HMDTRACK_OK;
  });
}

void hmdtrack_live_destroy(hmdtrack_live* live) {
  if (live == nullptr) return;
  const hmdtrack_status allowed = guarded(__func__, [&] {
    not_from_own_callback(live);
    return HMDTRACK_OK;
  });
  if (allowed != HMDTRACK_OK) return;  // refused, nothing freed: hmdtrack_last_error() says why
  try {
    live->tracker->stop();
  } catch (...) {
    // What stop() itself may throw (a failed pipeline is reported by next() and finished(), not by stop());
    // destroy has no one to tell, and frees all the same.
  }
  delete live;
}

hmdtrack_status hmdtrack_live_push(hmdtrack_live* live, int32_t role, const void* data, size_t size, int32_t stride,
                                   int64_t device_ns, int64_t host_ns) {
  return guarded(__func__, [&] {
    hmdtrack::PushSource& push = push_source(require(live, "live"));
    const hmdtrack::Frame f = pushed_frame(declared(live, role_of(role)), data, size, stride, device_ns, host_ns);
    return push.push(f) ? HMDTRACK_OK : HMDTRACK_NOT_DELIVERED;
  });
}

hmdtrack_status hmdtrack_live_push_lent(hmdtrack_live* live, int32_t role, const void* data, size_t size,
                                        int32_t stride, int64_t device_ns, int64_t host_ns,
                                        void (*release)(void* context), void* context) {
  bool handed_over = false;  // once PushSource has the frame, it releases it, whatever happens
  const hmdtrack_status status = guarded(__func__, [&] {
    hmdtrack::PushSource& push = push_source(require(live, "live"));
    const hmdtrack::Frame f = pushed_frame(declared(live, role_of(role)), data, size, stride, device_ns, host_ns);
    handed_over = true;
    return push.push_lent(f, release, context) ? HMDTRACK_OK : HMDTRACK_NOT_DELIVERED;
  });
  if (!handed_over && release != nullptr) release(context);
  return status;
}

hmdtrack_status hmdtrack_live_end_of_stream(hmdtrack_live* live) {
  return guarded(__func__, [&] {
    push_source(require(live, "live")).end_of_stream();
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_live_next(hmdtrack_live* live, hmdtrack_result* result, int64_t timeout_ns) {
  return guarded(__func__, [&] {
    require(live, "live");
    const auto& m = live->tracker->manifest();
    check_result(result, m.z_dim, m.y_dim);  // before a result is taken: a refused call loses none
    if (timeout_ns < 0) invalid("timeout_ns is " + std::to_string(timeout_ns) + ", expected ≥ 0");
    hmdtrack::LiveResult r;
    std::chrono::nanoseconds left(timeout_ns);
    while (!live->tracker->next(r, std::min(left, kWaitSlice))) {
      if (live->tracker->finished()) {
        // A last result may have come between the wait's end and finished() (LiveTracker::next).
        if (!live->tracker->next(r, std::chrono::nanoseconds(0))) return HMDTRACK_END;
        break;
      }
      if (left <= kWaitSlice) return HMDTRACK_TIMEOUT;
      left -= kWaitSlice;
    }
    write_live(r, result);
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_live_latest(hmdtrack_live* live, hmdtrack_result* result) {
  return guarded(__func__, [&] {
    require(live, "live");
    const auto& m = live->tracker->manifest();
    check_result(result, m.z_dim, m.y_dim);
    hmdtrack::LiveResult r;
    if (!live->tracker->latest(r)) return HMDTRACK_NONE_YET;
    write_live(r, result);
    return HMDTRACK_OK;
  });
}

int32_t hmdtrack_live_finished(const hmdtrack_live* live) {
  if (live == nullptr) return 0;
  try {
    return live->tracker->finished() ? 1 : 0;
  } catch (const std::exception& e) {
    set_error(__func__, e.what());
    return 1;  // the pipeline failed: nothing more will come, and next() says why
  } catch (...) {
    set_error(__func__, "an unknown exception");
    return 1;
  }
}

hmdtrack_status hmdtrack_live_stats_get(const hmdtrack_live* live, hmdtrack_live_stats* stats) {
  return guarded(__func__, [&] {
    require(live, "live");
    require(stats, "stats");
    check_size(stats->struct_size, kStatsSizeV1, "hmdtrack_live_stats");
    const hmdtrack::LiveStats s = live->tracker->stats();
    stats->frames_in = s.frames_in;
    stats->results = s.results;
    stats->capture_dropped = s.capture_dropped;
    stats->results_dropped = s.results_dropped;
    stats->delivered = s.source.delivered;
    stats->pool_exhausted = s.source.pool_exhausted;
    for (int k = 0; k < 3; ++k) stats->unmatched[k] = s.sync.unmatched[static_cast<std::size_t>(k)];
    stats->encode_ns = s.encode_ns;
    if (stats->struct_size >= kStatsSizeWithSync) {  // a caller built against the first header has no room
      for (std::size_t k = 0; k < 3; ++k) {
        stats->out_of_order[k] = s.sync.out_of_order[k];
        stats->flushed[k] = s.sync.flushed[k];
      }
      stats->late = s.source.late;
    }
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_live_reset_session(hmdtrack_live* live) {
  return guarded(__func__, [&] {
    require(live, "live")->tracker->reset_session();
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_live_set_neutral_hold(hmdtrack_live* live, int32_t holding) {
  return guarded(__func__, [&] {
    require(live, "live")->tracker->set_neutral_hold(holding != 0);
    return HMDTRACK_OK;
  });
}

hmdtrack_status hmdtrack_live_hold_neutral_for(hmdtrack_live* live, int64_t duration_ns) {
  return guarded(__func__, [&] {
    require(live, "live");
    if (duration_ns <= 0) invalid("duration_ns is " + std::to_string(duration_ns) + ", expected > 0");
    live->tracker->hold_neutral_for(std::chrono::nanoseconds(duration_ns));
    return HMDTRACK_OK;
  });
}

int32_t hmdtrack_live_has_session_reference(const hmdtrack_live* live) {
  if (live == nullptr) return 0;
  const auto& session = live->tracker->manifest().session;
  return session && session->referenced() ? 1 : 0;
}

uint32_t hmdtrack_live_z_dim(const hmdtrack_live* live) {
  return live == nullptr ? 0 : static_cast<uint32_t>(live->tracker->manifest().z_dim);
}

uint32_t hmdtrack_live_y_dim(const hmdtrack_live* live) {
  return live == nullptr ? 0 : static_cast<uint32_t>(live->tracker->manifest().y_dim);
}

}  // extern "C"

// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/live_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <future>
#include <limits>
#include <optional>
#include <mutex>
#include <thread>
#include <vector>

#include "hmdtrack/error.hpp"
#include "hmdtrack/model_package.hpp"
#include "util/affinity.hpp"
#include "util/doorbell.hpp"
#include "util/thread_name.hpp"

namespace hmdtrack {

namespace {

std::size_t role_index(CameraRole role) { return static_cast<std::size_t>(role); }

EncoderOptions with_slots(EncoderOptions options, int slots) {
  options.slots = slots;
  return options;
}

/// The pipeline thread's way out when the inference thread has ended (it failed).
struct StopStaging {};

/// Frames the synchronizer is holding, per role, in push order, with their sync ids.
class Held {
 public:
  explicit Held(std::size_t capacity) : frames_(capacity), ids_(capacity) {}
  void push(std::uint64_t id, FrameRef frame) {
    const std::size_t i = (head_ + size_) % frames_.size();
    frames_[i] = std::move(frame);
    ids_[i] = id;
    ++size_;
  }
  /// Lets go of every frame pushed before `id` (all of them when there is none).
  void release_before(std::optional<std::uint64_t> id) {
    while (size_ > 0 && (!id || ids_[head_] != *id)) {
      frames_[head_].reset();
      head_ = (head_ + 1) % frames_.size();
      --size_;
    }
  }
  const FrameRef* find(std::uint64_t id) const {
    for (std::size_t k = 0; k < size_; ++k) {
      const std::size_t i = (head_ + k) % frames_.size();
      if (ids_[i] == id) return &frames_[i];
    }
    return nullptr;
  }
  std::size_t size() const { return size_; }

 private:
  std::vector<FrameRef> frames_;
  std::vector<std::uint64_t> ids_;
  std::size_t head_ = 0;
  std::size_t size_ = 0;
};

/// Where start() puts the threads: `inference` (or kAnyCpu) for the inference thread, `rest` for the
/// others (empty: unpinned).
struct Placement {
  int inference = kAnyCpu;
  std::vector<int> rest;
};

Placement place_threads(const LiveTrackerOptions& opts) {
  const std::vector<int> cpus = detail::allowed_cpus();
  Placement p;
  if (opts.inference_cpu >= 0) {
    if (cpus.empty()) return p;  // a platform that does not pin
    if (std::find(cpus.begin(), cpus.end(), opts.inference_cpu) == cpus.end()) {
      throw Error("LiveTracker: inference_cpu " + std::to_string(opts.inference_cpu) +
                  " is not among the CPUs the starting thread may run on (" + detail::cpu_list(cpus) + ")");
    }
    p.inference = opts.inference_cpu;
  } else if (opts.inference_cpu == kAutoCpu) {
    if (opts.encoder.intra_op_threads != 1 || cpus.size() < 2) return p;
    p.inference = cpus.back();
  } else if (opts.inference_cpu != kAnyCpu) {
    throw Error("LiveTracker: inference_cpu must be a CPU number, kAutoCpu or kAnyCpu, got " +
                std::to_string(opts.inference_cpu));
  } else {
    return p;
  }
  for (int cpu : cpus) {
    if (cpu != p.inference) p.rest.push_back(cpu);
  }
  if (p.rest.empty()) p.rest = cpus;  // one CPU: the others share it
  return p;
}

/// Runs the calling thread on `cpus` until the end of the scope (threads started meanwhile inherit
/// them), then on what it had.
class RunThisThreadOn {
 public:
  explicit RunThisThreadOn(const std::vector<int>& cpus) : before_(detail::allowed_cpus()) {
    if (!cpus.empty()) {
      detail::run_this_thread_on(cpus);
      restore_ = true;
    }
  }
  ~RunThisThreadOn() {
    if (!restore_) return;
    try {
      detail::run_this_thread_on(before_);
    } catch (const Error&) {  // it ran on them a moment ago
    }
  }
  RunThisThreadOn(const RunThisThreadOn&) = delete;
  RunThisThreadOn& operator=(const RunThisThreadOn&) = delete;

 private:
  std::vector<int> before_;
  bool restore_ = false;
};

double tolerance_rate(const std::vector<SourceCamera>& cams) {
  double rate = 0;
  for (const auto& c : cams) rate = std::max(rate, c.rate_hz);
  if (!(rate > 0)) throw Error("LiveTracker: the source does not say its cameras' frame rate");
  return rate;
}

}  // namespace

struct LiveTracker::Impl {
  std::unique_ptr<FrameSource> source;
  ModelPackage package;
  LiveTrackerOptions options;
  Encoder encoder;
  Regressor regressor;
  std::array<std::unique_ptr<Preprocessor>, 3> preprocess;
  Synchronizer sync;
  std::array<Held, 3> held;
  BoundedQueue<FrameRef> capture;
  // Two stages over two encoder slots: the pipeline thread synchronizes and preprocesses set t+1 into
  // one slot while the inference thread runs the encoder on set t in the other; the pipeline thread
  // then delivers set t (regressor, result, callback, sinks) and reuses its slot. The inference
  // thread does nothing but encoder runs: whatever else it touched between them (the regressor's
  // 256 KB, a result, the queues' wake-ups) would be evicting ONNX Runtime's working set from its
  // core's caches, and the next run would pay for it (docs/performance.md). Slot numbers go
  // staged → encoded → delivered (idle) → staged.
  static constexpr int kSlots = 2;
  BoundedQueue<int> ready_slots;  // preprocessed, for the encoder
  struct Encoded {
    int slot = -1;
    Timestamp encode_ns = 0;
  };
  BoundedQueue<Encoded> encoded;  // run through the encoder, for delivery (never more than kSlots)
  std::array<int, kSlots> idle_slots{};  // delivered, free to stage into (pipeline thread only)
  int idle_count = 0;
  // The pipeline thread's one place to sleep: rung by every frame queued for it, every encoder run
  // done and every close of those two queues.
  detail::Doorbell bell;
  struct Staged {  // what the earlier stages know of a set, for its result
    Timestamp timestamp = 0, host_capture_ns = 0, sync_ns = 0, preprocess_ns = 0;
    std::array<Timestamp, 3> frame_timestamps{};
    std::array<std::uint64_t, 3> frame_sequence{};
    std::array<std::int64_t, 3> skew_ns{};
    bool neutral = false;  // encoded as a neutral hold's frame
  };
  std::array<Staged, kSlots> staged;
  std::optional<Timestamp> source_hold_end;  // the source's own neutral hold (a recording's)
  // With EncoderOptions::spin (deterministic replay) the two stages hand slots over by watching the
  // queue for a while before sleeping, as ONNX Runtime's own threads spin between runs — when ONNX
  // Runtime's threads leave a core for it (a spinning stage beside an encoder on every core only
  // takes cycles from it). Live, they sleep at once and leave the cores to capture.
  std::chrono::nanoseconds spin_ns{0};
  static bool spins(const EncoderOptions& e) {
    const int cores = static_cast<int>(std::thread::hardware_concurrency());
    return e.spin && e.intra_op_threads > 0 && e.intra_op_threads < cores;
  }
  BoundedQueue<LiveResult> results;
  std::function<void(const LiveResult&)> callback;
  std::vector<std::shared_ptr<ResultSink>> sinks;
  std::thread pipeline;
  std::thread inference;
  // The pipeline thread's id once it runs: the callback and the sinks run on it, and it cannot wait for itself.
  std::atomic<std::thread::id> pipeline_id{};
  std::atomic<bool> stopped{false};  // stop() was called: a tracker starts once
  std::atomic<bool> finished{false};
  std::atomic<bool> new_session{false};  // reset_session(): the inference thread resets before its next run
  std::atomic<bool> neutral_hold{false};  // set_neutral_hold(): the sets staged from now on are a hold's
  // hold_neutral_for()'s request for the pipeline thread: a duration (ns, > 0), kEndHold or kNoRequest.
  static constexpr std::int64_t kNoRequest = 0, kEndHold = -1;
  std::atomic<std::int64_t> hold_request{kNoRequest};
  std::optional<Timestamp> timed_hold_end;  // the current hold_neutral_for()'s (pipeline thread only)
  Placement placement;
  std::atomic<std::uint64_t> frames_in{0};
  mutable std::mutex failure_mutex;
  std::exception_ptr failure;  // the pipeline's error, for the caller's thread (guarded by failure_mutex)

  void fail(std::exception_ptr e) {
    std::lock_guard<std::mutex> lock(failure_mutex);
    if (!failure) failure = std::move(e);
  }
  void rethrow_failure() const {
    std::exception_ptr e;
    {
      std::lock_guard<std::mutex> lock(failure_mutex);
      e = failure;
    }
    if (e) std::rethrow_exception(e);
  }

  mutable std::mutex latest_mutex;
  LiveResult latest;
  bool has_latest = false;
  LiveResult work;  // the result being built (pipeline thread only)
  mutable std::mutex stats_mutex;
  SyncStats sync_stats;
  std::uint64_t results_count = 0;
  std::uint64_t encode_ns_total = 0;  // of the results counted (guarded by stats_mutex)
  std::uint64_t next_id = 0;

  Impl(std::unique_ptr<FrameSource> src, const std::filesystem::path& model, const LiveTrackerOptions& opts)
      : source(std::move(src)),
        package(ModelPackage::load(model)),
        options(opts),
        encoder(package, with_slots(opts.encoder, kSlots)),
        regressor(package),
        sync(Synchronizer::tolerance_for_rate(tolerance_rate(source->cameras())), opts.sync_queue),
        held{Held(opts.sync_queue + 1), Held(opts.sync_queue + 1), Held(opts.sync_queue + 1)},
        capture(opts.capture_queue, opts.capture_policy),
        ready_slots(kSlots, DropPolicy::block),
        encoded(kSlots, DropPolicy::block),
        spin_ns(spins(opts.encoder) ? std::chrono::microseconds(500) : std::chrono::microseconds(0)),
        results(opts.result_queue, DropPolicy::drop_oldest) {
    source_hold_end = source->neutral_hold_end();
    const ModelManifest& m = package.manifest();
    if (m.y_dim > LiveResult::kMaxCode || m.z_dim > LiveResult::kMaxCode) {
      throw Error("LiveTracker: the package's y or z has more than " + std::to_string(LiveResult::kMaxCode) + " values");
    }
    for (const SourceCamera& c : source->cameras()) {
      if (c.role == CameraRole::rig) continue;
      const ModelInput* input = nullptr;
      for (const auto& in : m.inputs) {
        if (in.role == c.role) input = &in;
      }
      if (input == nullptr) throw Error("LiveTracker: the model has no input for camera role " + std::string(to_string(c.role)));
      std::optional<CropBox> crop;
      if (auto it = opts.crops.find(c.role); it != opts.crops.end()) crop = it->second;
      preprocess[role_index(c.role)] = std::make_unique<Preprocessor>(*input, c.width, c.height, c.format, crop);
    }
    for (CameraRole role : kHeadsetRoles) {
      if (!preprocess[role_index(role)]) throw Error("LiveTracker: the source has no " + std::string(to_string(role)) + " camera");
    }
  }

  bool failed() const {
    std::lock_guard<std::mutex> lock(failure_mutex);
    return failure != nullptr;
  }

  /// The pipeline thread: sync and preprocessing of every frame, delivery of every encoded set.
  void run() {
    try {
      stage();
    } catch (const StopStaging&) {
    } catch (...) {
      fail(std::current_exception());
    }
    {
      std::lock_guard<std::mutex> lock(stats_mutex);
      sync_stats = sync.stats();
    }
    ready_slots.close();  // the inference thread runs what is staged, then closes `encoded`
    // What is still in the encoder is delivered in order, until the inference thread ends (after an
    // error only taken, not delivered: the inference thread is never left waiting on this one).
    while (auto e = encoded.pop(std::chrono::hours(24))) {
      if (failed()) continue;
      try {
        deliver(*e);
      } catch (...) {
        fail(std::current_exception());
      }
    }
    finished.store(true);
    results.close();
  }

  void stage() {
    while (true) {
      const std::uint64_t seen = bell.rings();  // read before looking: a ring after it ends the wait
      while (auto e = encoded.try_pop()) deliver(*e);
      if (auto frame = capture.try_pop()) {
        accept(std::move(*frame));
        continue;
      }
      if (capture.closed() || encoded.closed()) return;  // stop(), or the inference thread failed
      if (source->finished() && capture.size() == 0) {
        sync.flush();
        for (auto& h : held) h.release_before(std::nullopt);
        return;
      }
      // (a source that finishes rings nobody: its end is seen within the timeout)
      bell.wait(seen, std::chrono::milliseconds(5), spin_ns);
    }
  }

  /// The inference thread: the encoder on each staged set, in order, and nothing else.
  void infer() {
    try {
      while (true) {
        auto slot = ready_slots.pop(std::chrono::milliseconds(50), spin_ns);
        if (!slot) {
          if (ready_slots.closed()) break;
          continue;
        }
        if (new_session.exchange(false)) encoder.reset_session();
        encoder.set_neutral_hold(staged[static_cast<std::size_t>(*slot)].neutral);
        const Timestamp t0 = monotonic_now();
        encoder.run(*slot);
        encoded.push({*slot, monotonic_now() - t0});
        bell.ring();
      }
    } catch (...) {
      fail(std::current_exception());
    }
    encoded.close();  // the pipeline thread must not wait for a slot that will not come back
    bell.ring();
  }

  /// Pipeline thread: a slot to stage into — an idle one, or the next the encoder is done with, once
  /// delivered (at most one encoder run away).
  int acquire_slot() {
    while (idle_count == 0) {
      const std::uint64_t seen = bell.rings();
      if (auto e = encoded.try_pop()) {
        deliver(*e);
        continue;
      }
      if (encoded.closed()) throw StopStaging{};
      bell.wait(seen, std::chrono::milliseconds(50), spin_ns);
    }
    return idle_slots[static_cast<std::size_t>(--idle_count)];
  }

  void accept(FrameRef frame) {
    frames_in.fetch_add(1, std::memory_order_relaxed);
    const CameraRole role = frame->role;
    if (role == CameraRole::rig) return;
    const std::size_t r = role_index(role);
    const std::uint64_t id = next_id++;
    const Timestamp arrived = monotonic_now();
    if (sync.push(role, {frame->device_ns, id})) {
      // The synchronizer may have dropped this role's oldest frame to make room.
      held[r].release_before(sync.oldest_waiting(role));
      held[r].push(id, std::move(frame));
    }
    while (auto set = sync.pop()) process(*set, arrived);
    for (CameraRole ro : kHeadsetRoles) held[role_index(ro)].release_before(sync.oldest_waiting(ro));
    std::lock_guard<std::mutex> lock(stats_mutex);
    sync_stats = sync.stats();
  }

  /// Pipeline thread: preprocesses a synchronized set into an idle input slot and hands it on.
  void process(const SyncedSet& set, Timestamp arrived) {
    const int slot = acquire_slot();
    Staged& st = staged[static_cast<std::size_t>(slot)];
    const Timestamp t0 = monotonic_now();
    st.sync_ns = t0 - arrived;
    for (CameraRole role : kHeadsetRoles) {
      const std::size_t r = role_index(role);
      const FrameRef* f = held[r].find(set.items[r].id);
      if (f == nullptr) throw Error("LiveTracker: internal: a synchronized frame is no longer held");
      const Frame& fr = **f;
      preprocess[r]->run({fr.data, fr.width, fr.height, fr.stride, fr.format}, encoder.input(role, slot));
      st.frame_timestamps[r] = fr.device_ns;
      st.frame_sequence[r] = fr.sequence;
      st.skew_ns[r] = set.skew_ns[r];
      if (role == CameraRole::mouth) st.host_capture_ns = fr.host_ns;
    }
    st.timestamp = set.timestamp;
    const std::int64_t request = hold_request.exchange(kNoRequest);
    if (request == kEndHold) timed_hold_end.reset();
    if (request > 0) {  // saturated: a hold of nanoseconds::max() lasts until set_neutral_hold(false)
      timed_hold_end = request > std::numeric_limits<Timestamp>::max() - set.timestamp
                           ? std::numeric_limits<Timestamp>::max()
                           : set.timestamp + request;
    }
    st.neutral = neutral_hold.load() || (timed_hold_end && set.timestamp < *timed_hold_end) ||
                 (source_hold_end && set.timestamp < *source_hold_end);
    st.preprocess_ns = monotonic_now() - t0;
    ready_slots.push(slot);
  }

  /// Pipeline thread: the regressor on an encoded slot, the result to everyone; the slot is idle after.
  void deliver(const Encoded& e) {
    const int slot = e.slot;
    const Timestamp encode_ns = e.encode_ns;
    LiveResult& out = work;
    const Staged& st = staged[static_cast<std::size_t>(slot)];
    const Timestamp t2 = monotonic_now();
    out.timestamp = st.timestamp;
    out.host_capture_ns = st.host_capture_ns;
    out.sync_ns = st.sync_ns;
    out.preprocess_ns = st.preprocess_ns;
    out.frame_timestamps = st.frame_timestamps;
    out.frame_sequence = st.frame_sequence;
    out.skew_ns = st.skew_ns;
    out.encode_ns = encode_ns;
    const int ny = encoder.y_dim();
    std::copy(encoder.mu(slot), encoder.mu(slot) + ny, out.y.begin());
    std::copy(encoder.log_sigma(slot), encoder.log_sigma(slot) + ny, out.log_sigma.begin());
    idle_slots[static_cast<std::size_t>(idle_count++)] = slot;  // its outputs are copied: it may be staged into
    regressor.apply(out.y.data(), out.z.data());
    const Timestamp t3 = monotonic_now();
    bool finite = true;
    for (int i = 0; i < ny; ++i) finite = finite && std::isfinite(out.y[i]);
    for (int i = 0; i < regressor.z_dim(); ++i) finite = finite && std::isfinite(out.z[i]);
    out.confidence = posterior_confidence(out.log_sigma.data(), ny);
    out.is_valid = finite && std::isfinite(out.confidence) && out.confidence >= options.min_confidence;
    out.neutral_hold = st.neutral;
    out.y_dim = ny;
    out.z_dim = regressor.z_dim();
    out.regress_ns = t3 - t2;
    out.host_done_ns = monotonic_now();
    out.latency_ns = out.host_done_ns - out.host_capture_ns;
    {
      std::lock_guard<std::mutex> lock(stats_mutex);
      out.sequence = results_count++;
      encode_ns_total += static_cast<std::uint64_t>(encode_ns);
    }
    if (callback) callback(out);
    for (auto& s : sinks) s->write(out);
    {
      std::lock_guard<std::mutex> lock(latest_mutex);
      latest = out;
      has_latest = true;
    }
    results.push(out);
  }
};

LiveTracker::LiveTracker(std::unique_ptr<FrameSource> source, const std::filesystem::path& model,
                         const LiveTrackerOptions& options) {
  if (!source) throw Error("LiveTracker: no source");
  impl_ = std::make_unique<Impl>(std::move(source), model, options);
}

LiveTracker::~LiveTracker() {
  if (std::this_thread::get_id() == impl_->pipeline_id.load()) {
    // It cannot join the thread it runs on, and freeing what that thread is using would crash later, elsewhere.
    std::fputs("hmdtrack: a LiveTracker destroyed from its own result callback or sink, on its pipeline thread, which "
               "it would have to wait for: destroy it from another thread\n",
               stderr);
    std::abort();
  }
  stop();
}

// The pipeline thread reads both without a lock: they are set before start() (its thread runs once started),
// from the thread that starts and stops the tracker.
void LiveTracker::on_result(std::function<void(const LiveResult&)> callback) {
  if (impl_->pipeline.joinable() || impl_->stopped) throw Error("LiveTracker: on_result() is set before start()");
  impl_->callback = std::move(callback);
}
void LiveTracker::add_sink(std::shared_ptr<ResultSink> sink) {
  if (impl_->pipeline.joinable() || impl_->stopped) throw Error("LiveTracker: add_sink() is called before start()");
  impl_->sinks.push_back(std::move(sink));
}

void LiveTracker::start() {
  Impl& d = *impl_;
  if (d.stopped) throw Error("LiveTracker: stopped; a tracker starts once (make a new one to track again)");
  // (either thread: a start() that failed after the inference thread began leaves it for stop())
  if (d.pipeline.joinable() || d.inference.joinable()) throw Error("LiveTracker: already started");
  // ONNX Runtime's first runs allocate and plan, some of it per thread (a first run on a new thread
  // took 30 ms where the next took 0.2): they are made on the inference thread itself, and the source
  // starts only once they are done, not on the first camera frames. (The thread owns the promise: it
  // may still be inside set_value() when this function has returned.)
  d.placement = place_threads(d.options);
  std::promise<void> promise;
  std::future<void> warmed = promise.get_future();
  d.inference = std::thread([&d, warm = std::move(promise)]() mutable {
    detail::name_this_thread("hmdtrack-infer");
    try {
      if (d.placement.inference != kAnyCpu) detail::run_this_thread_on({d.placement.inference});
      for (int i = 0; i < 3 * Impl::kSlots; ++i) d.encoder.run(i % Impl::kSlots);
      d.encoder.reset_session();  // the warm-up's blank frames are no one's session
      warm.set_value();
    } catch (...) {
      warm.set_exception(std::current_exception());
      return;
    }
    d.infer();
  });
  try {
    warmed.get();
  } catch (...) {
    d.inference.join();
    throw;
  }
  for (int slot = 0; slot < Impl::kSlots; ++slot) d.idle_slots[static_cast<std::size_t>(slot)] = slot;
  d.idle_count = Impl::kSlots;
  // The pipeline thread and the source's threads inherit the CPUs left to them from this thread.
  RunThisThreadOn rest(d.placement.rest);
  d.pipeline = std::thread([&d] {
    d.pipeline_id = std::this_thread::get_id();
    detail::name_this_thread("hmdtrack-sync");
    d.run();
  });
  d.source->start([&d](FrameRef frame) {
    d.capture.push(std::move(frame));
    d.bell.ring();
  });
}

void LiveTracker::stop() {
  Impl& d = *impl_;
  if (std::this_thread::get_id() == d.pipeline_id.load()) {
    throw Error("LiveTracker: stop() from its own result callback or sink, on the pipeline thread, which it would "
                "have to wait for: stop it from another thread");
  }
  d.stopped = true;
  // Phase one: nothing produces or consumes any more ...
  d.capture.close();  // a source blocked on a full queue returns, the pipeline thread ends its staging
  d.bell.ring();
  d.source->stop();
  // The pipeline thread delivers what is still in the encoder (a slot it waits for comes back after
  // at most one encoder run) and closes the staged-set queue; the inference thread ends after it.
  if (d.pipeline.joinable()) d.pipeline.join();
  d.pipeline_id = std::thread::id{};  // ended and joined: its id may be another thread's from now on
  d.ready_slots.close();  // (the pipeline thread closes it when it ends; here also when it never ran)
  if (d.inference.joinable()) d.inference.join();
  d.results.close();
  // Every frame goes back to its source now (a pool, the driver, a lender), not when the tracker dies.
  for (auto& h : d.held) h.release_before(std::nullopt);
  while (d.capture.try_pop()) {
  }
  // ... phase two (the destructor) frees.
}

bool LiveTracker::finished() const {
  impl_->rethrow_failure();
  return impl_->finished.load();
}

bool LiveTracker::next(LiveResult& out, std::chrono::nanoseconds timeout) {
  auto r = impl_->results.pop(timeout);
  if (!r) {
    impl_->rethrow_failure();
    return false;
  }
  out = *r;
  return true;
}

bool LiveTracker::latest(LiveResult& out) const {
  std::lock_guard<std::mutex> lock(impl_->latest_mutex);
  if (!impl_->has_latest) return false;
  out = impl_->latest;
  return true;
}

LiveStats LiveTracker::stats() const {
  const Impl& d = *impl_;
  LiveStats s;
  s.frames_in = d.frames_in.load();
  {
    std::lock_guard<std::mutex> lock(d.stats_mutex);
    s.results = d.results_count;
    s.encode_ns = d.encode_ns_total;  // in the same snapshot as the count
    s.sync = d.sync_stats;
  }
  s.capture_dropped = d.capture.dropped();
  s.results_dropped = d.results.dropped();
  s.source = d.source->stats();
  return s;
}

int LiveTracker::inference_cpu() const { return impl_->placement.inference; }

const ModelManifest& LiveTracker::manifest() const { return impl_->package.manifest(); }
FrameSource& LiveTracker::source() { return *impl_->source; }

void LiveTracker::reset_session() { impl_->new_session = true; }
void LiveTracker::set_neutral_hold(bool holding) {
  impl_->neutral_hold = holding;
  if (!holding) impl_->hold_request = Impl::kEndHold;
}

void LiveTracker::hold_neutral_for(std::chrono::nanoseconds duration) {
  if (duration.count() <= 0) {
    throw Error("LiveTracker::hold_neutral_for: a neutral hold lasts a positive time, got " +
                std::to_string(duration.count()) + " ns");
  }
  impl_->hold_request = duration.count();
}

}  // namespace hmdtrack

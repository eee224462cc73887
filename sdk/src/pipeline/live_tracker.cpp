// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/live_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <future>
#include <mutex>
#include <thread>
#include <vector>

#include "hmdtrack/error.hpp"
#include "hmdtrack/model_package.hpp"
#include "util/thread_name.hpp"

namespace hmdtrack {

namespace {

std::size_t role_index(CameraRole role) { return static_cast<std::size_t>(role); }

EncoderOptions with_slots(EncoderOptions options, int slots) {
  options.slots = slots;
  return options;
}

/// The pipeline thread's way out when the slots are closed (stop(), or inference failed).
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
  // Two stages over two encoder slots: the pipeline thread preprocesses set t+1 into one slot while
  // the inference thread runs the encoder on set t in the other and delivers its result. Slot numbers
  // go round these two queues. (A third stage, delivery on a thread of its own, measured slower on
  // two cores: docs/performance.md.)
  static constexpr int kSlots = 2;
  BoundedQueue<int> free_slots;
  BoundedQueue<int> ready_slots;  // preprocessed, for the encoder
  struct Staged {  // what the earlier stages know of a set, for its result
    Timestamp timestamp = 0, host_capture_ns = 0, sync_ns = 0, preprocess_ns = 0;
    std::array<Timestamp, 3> frame_timestamps{};
    std::array<std::uint64_t, 3> frame_sequence{};
    std::array<std::int64_t, 3> skew_ns{};
  };
  std::array<Staged, kSlots> staged;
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
  std::atomic<bool> finished{false};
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
  LiveResult work;  // the result being built (inference thread only)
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
        free_slots(kSlots, DropPolicy::block),
        ready_slots(kSlots, DropPolicy::block),
        spin_ns(spins(opts.encoder) ? std::chrono::microseconds(500) : std::chrono::microseconds(0)),
        results(opts.result_queue, DropPolicy::drop_oldest) {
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

  void run() {
    try {
      while (true) {
        auto frame = capture.pop(std::chrono::milliseconds(5));
        if (!frame) {
          if (capture.closed()) break;
          if (source->finished() && capture.size() == 0) {
            sync.flush();
            for (auto& h : held) h.release_before(std::nullopt);
            break;
          }
          continue;
        }
        accept(std::move(*frame));
      }
    } catch (const StopStaging&) {
    } catch (...) {
      fail(std::current_exception());
    }
    {
      std::lock_guard<std::mutex> lock(stats_mutex);
      sync_stats = sync.stats();
    }
    ready_slots.close();  // the inference thread finishes what is staged, then ends the results
  }

  /// The inference thread: the encoder, regressor and delivery for each staged set, in order.
  void infer() {
    try {
      while (true) {
        auto slot = ready_slots.pop(std::chrono::milliseconds(50), spin_ns);
        if (!slot) {
          if (ready_slots.closed()) break;
          continue;
        }
        const Timestamp t0 = monotonic_now();
        encoder.run(*slot);
        deliver(*slot, monotonic_now() - t0);
      }
    } catch (...) {
      fail(std::current_exception());
      free_slots.close();  // the pipeline thread must not wait for a slot that will not come back
    }
    finished.store(true);
    results.close();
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

  /// Pipeline thread: preprocesses a synchronized set into a free input slot and hands it on.
  void process(const SyncedSet& set, Timestamp arrived) {
    auto slot = free_slots.pop(std::chrono::hours(24), spin_ns);  // at most one encoder run away
    if (!slot) {
      if (free_slots.closed()) throw StopStaging{};
      throw Error("LiveTracker: internal: no input slot came back");
    }
    Staged& st = staged[static_cast<std::size_t>(*slot)];
    const Timestamp t0 = monotonic_now();
    st.sync_ns = t0 - arrived;
    for (CameraRole role : kHeadsetRoles) {
      const std::size_t r = role_index(role);
      const FrameRef* f = held[r].find(set.items[r].id);
      if (f == nullptr) throw Error("LiveTracker: internal: a synchronized frame is no longer held");
      const Frame& fr = **f;
      preprocess[r]->run({fr.data, fr.width, fr.height, fr.stride, fr.format}, encoder.input(role, *slot));
      st.frame_timestamps[r] = fr.device_ns;
      st.frame_sequence[r] = fr.sequence;
      st.skew_ns[r] = set.skew_ns[r];
      if (role == CameraRole::mouth) st.host_capture_ns = fr.host_ns;
    }
    st.timestamp = set.timestamp;
    st.preprocess_ns = monotonic_now() - t0;
    ready_slots.push(*slot);
  }

  /// Inference thread: the regressor on an encoded slot (its encoder run took `encode_ns`), the result
  /// to everyone.
  void deliver(int slot, Timestamp encode_ns) {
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
    free_slots.push(slot);  // its outputs are copied: the pipeline thread may fill it again
    regressor.apply(out.y.data(), out.z.data());
    const Timestamp t3 = monotonic_now();
    float var = 0;  // Σ σ², σ² = exp(2 log σ), in float: a mean of 256 needs no more
    bool finite = true;
    for (int i = 0; i < ny; ++i) {
      var += std::exp(2.0f * out.log_sigma[i]);
      finite = finite && std::isfinite(out.y[i]);
    }
    for (int i = 0; i < regressor.z_dim(); ++i) finite = finite && std::isfinite(out.z[i]);
    out.confidence = std::exp(-var / static_cast<float>(std::max(ny, 1)));
    out.is_valid = finite && std::isfinite(out.confidence) && out.confidence >= options.min_confidence;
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

LiveTracker::~LiveTracker() { stop(); }

void LiveTracker::on_result(std::function<void(const LiveResult&)> callback) { impl_->callback = std::move(callback); }
void LiveTracker::add_sink(std::shared_ptr<ResultSink> sink) { impl_->sinks.push_back(std::move(sink)); }

void LiveTracker::start() {
  Impl& d = *impl_;
  if (d.pipeline.joinable()) throw Error("LiveTracker: already started");
  // ONNX Runtime's first runs allocate and plan, some of it per thread (a first run on a new thread
  // took 30 ms where the next took 0.2): they are made on the inference thread itself, and the source
  // starts only once they are done, not on the first camera frames. (The thread owns the promise: it
  // may still be inside set_value() when this function has returned.)
  std::promise<void> promise;
  std::future<void> warmed = promise.get_future();
  d.inference = std::thread([&d, warm = std::move(promise)]() mutable {
    detail::name_this_thread("hmdtrack-infer");
    try {
      for (int i = 0; i < 3 * Impl::kSlots; ++i) d.encoder.run(i % Impl::kSlots);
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
  for (int slot = 0; slot < Impl::kSlots; ++slot) d.free_slots.push(slot);
  d.pipeline = std::thread([&d] {
    detail::name_this_thread("hmdtrack-sync");
    d.run();
  });
  d.source->start([&d](FrameRef frame) { d.capture.push(std::move(frame)); });
}

void LiveTracker::stop() {
  Impl& d = *impl_;
  // Phase one: nothing produces or consumes any more ...
  d.capture.close();     // a source blocked on a full queue returns
  d.free_slots.close();  // a pipeline thread waiting for an input slot returns
  d.source->stop();
  if (d.pipeline.joinable()) d.pipeline.join();
  d.ready_slots.close();  // (the pipeline thread closes it when it ends; here also when it never ran)
  if (d.inference.joinable()) d.inference.join();  // after the sets already staged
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

const ModelManifest& LiveTracker::manifest() const { return impl_->package.manifest(); }
FrameSource& LiveTracker::source() { return *impl_->source; }

}  // namespace hmdtrack

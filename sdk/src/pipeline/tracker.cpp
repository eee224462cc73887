// SPDX-License-Identifier: Apache-2.0
#include <algorithm>
#include <chrono>
#include <optional>

#include "hmdtrack/error.hpp"
#include "hmdtrack/recording.hpp"
#include "hmdtrack/tracker.hpp"

namespace hmdtrack {

struct Tracker::Impl {
  struct Event {
    Timestamp timestamp;
    CameraRole role;
    std::uint64_t index;
  };

  RecordingReader recording;
  ModelPackage package;
  Encoder encoder;
  Regressor regressor;
  Synchronizer sync;
  std::array<std::size_t, 3> camera{};  // recording camera index per role
  std::vector<std::optional<Preprocessor>> preprocessors;
  std::vector<Event> events;  // every frame of the three cameras, in timestamp order
  std::size_t cursor = 0;
  std::array<Image, 3> images;
  TrackerStats stats;
  std::optional<std::chrono::steady_clock::time_point> started;

  static std::int64_t tolerance(const RecordingReader& rec) {
    double rate = 0;
    for (CameraRole role : kHeadsetRoles) rate = std::max(rate, rec.cameras()[rec.camera_for_role(role)].rate_hz);
    return Synchronizer::tolerance_for_rate(rate);
  }

  Impl(const std::filesystem::path& recording_path, const std::filesystem::path& model_path, const TrackerOptions& options)
      : recording(recording_path),
        package(ModelPackage::load(model_path)),
        encoder(package, options.encoder),
        regressor(package),
        sync(tolerance(recording)) {
    preprocessors.resize(kHeadsetRoles.size());
    for (CameraRole role : kHeadsetRoles) {
      const auto r = static_cast<std::size_t>(role);
      camera[r] = recording.camera_for_role(role);
      const CameraInfo& cam = recording.cameras()[camera[r]];
      std::optional<CropBox> crop;
      if (auto it = options.crops.find(role); it != options.crops.end()) crop = it->second;
      preprocessors[r].emplace(package.manifest().input(role), cam.width, cam.height, cam.format, crop);
      const auto& frames = recording.frames(camera[r]);
      for (std::size_t i = 0; i < frames.size(); ++i) events.push_back({frames[i].timestamp, role, i});
    }
    // Deterministic replay order: by time, ties broken by role so that runs are reproducible.
    std::stable_sort(events.begin(), events.end(), [](const Event& a, const Event& b) {
      return a.timestamp != b.timestamp ? a.timestamp < b.timestamp : a.role < b.role;
    });
  }

  std::optional<SyncedSet> next_set() {
    while (true) {
      if (auto set = sync.pop()) return set;
      if (cursor == events.size()) {
        sync.flush();
        return std::nullopt;
      }
      const Event& e = events[cursor++];
      sync.push(e.role, {e.timestamp, e.index});
      ++stats.frames_in;
    }
  }
};

Tracker::Tracker(const std::filesystem::path& recording, const std::filesystem::path& model, const TrackerOptions& options)
    : impl_(std::make_unique<Impl>(recording, model, options)) {}

Tracker::~Tracker() = default;

bool Tracker::next(TrackResult& out) {
  Impl& d = *impl_;
  const auto t0 = std::chrono::steady_clock::now();
  if (!d.started) d.started = t0;
  std::optional<SyncedSet> set = d.next_set();
  if (set) {
    // Only matched frames are decoded: sync needs timestamps alone.
    for (CameraRole role : kHeadsetRoles) {
      const auto r = static_cast<std::size_t>(role);
      d.recording.read_image(d.camera[r], set->items[r].id, d.images[r]);
      d.preprocessors[r]->run(d.images[r].view(), d.encoder.input(role));
      out.frame_timestamps[r] = set->items[r].timestamp;
      out.frame_index[r] = set->items[r].id;
      out.skew_ns[r] = set->skew_ns[r];
    }
    const auto e0 = std::chrono::steady_clock::now();
    d.encoder.run();
    d.stats.encode_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - e0).count();
    const std::size_t ny = static_cast<std::size_t>(d.encoder.y_dim());
    out.timestamp = set->timestamp;
    out.y.assign(d.encoder.mu(), d.encoder.mu() + ny);
    out.log_sigma.assign(d.encoder.log_sigma(), d.encoder.log_sigma() + ny);
    out.z.resize(static_cast<std::size_t>(d.regressor.z_dim()));
    d.regressor.apply(out.y.data(), out.z.data());
    ++d.stats.results;
  }
  d.stats.sync = d.sync.stats();
  d.stats.total_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - *d.started).count();
  return set.has_value();
}

const TrackerStats& Tracker::stats() const { return impl_->stats; }
const ModelManifest& Tracker::manifest() const { return impl_->package.manifest(); }

}  // namespace hmdtrack

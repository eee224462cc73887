// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/tracker.hpp"

#include <chrono>
#include <optional>
#include <string>

#include "hmdtrack/headset_frames.hpp"

namespace hmdtrack {

struct Tracker::Impl {
  ModelPackage package;
  Encoder encoder;
  Regressor regressor;
  HeadsetFrameReader frames;
  TrackerStats stats;
  std::optional<std::chrono::steady_clock::time_point> started;
  std::optional<Timestamp> neutral_hold_end;  // the recording's: its headset frames before it are the hold

  Impl(const std::filesystem::path& recording, const std::filesystem::path& model, const TrackerOptions& options)
      : package(ModelPackage::load(model)),
        encoder(package, options.encoder),
        regressor(package),
        frames(recording, package.manifest().inputs, options.crops),
        neutral_hold_end(hmdtrack::neutral_hold_end(frames.recording())) {}
};

Tracker::Tracker(const std::filesystem::path& recording, const std::filesystem::path& model, const TrackerOptions& options)
    : impl_(std::make_unique<Impl>(recording, model, options)) {}

Tracker::~Tracker() = default;

bool Tracker::next(TrackResult& out) {
  Impl& d = *impl_;
  const auto t0 = std::chrono::steady_clock::now();
  if (!d.started) d.started = t0;
  SyncedSet set;
  // Preprocessing writes straight into the encoder's input tensors.
  const bool more = d.frames.next(set, {d.encoder.input(CameraRole::mouth), d.encoder.input(CameraRole::eye_left),
                                        d.encoder.input(CameraRole::eye_right)});
  if (more) {
    for (std::size_t r = 0; r < kHeadsetRoles.size(); ++r) {
      out.frame_timestamps[r] = set.items[r].timestamp;
      out.frame_index[r] = set.items[r].id;
      out.skew_ns[r] = set.skew_ns[r];
    }
    out.neutral_hold = d.neutral_hold_end && set.timestamp < *d.neutral_hold_end;
    d.encoder.set_neutral_hold(out.neutral_hold);
    const auto e0 = std::chrono::steady_clock::now();
    d.encoder.run();
    d.stats.encode_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - e0).count();
    const std::size_t ny = static_cast<std::size_t>(d.encoder.y_dim());
    out.timestamp = set.timestamp;
    out.y.assign(d.encoder.mu(), d.encoder.mu() + ny);
    out.log_sigma.assign(d.encoder.log_sigma(), d.encoder.log_sigma() + ny);
    out.z.resize(static_cast<std::size_t>(d.regressor.z_dim()));
    d.regressor.apply(out.y.data(), out.z.data());
    ++d.stats.results;
  }
  d.stats.frames_in = d.frames.frames_in();
  d.stats.sync = d.frames.sync_stats();
  d.stats.total_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - *d.started).count();
  return more;
}

const TrackerStats& Tracker::stats() const { return impl_->stats; }
const ModelManifest& Tracker::manifest() const { return impl_->package.manifest(); }

}  // namespace hmdtrack

// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/headset_frames.hpp"

#include <algorithm>
#include <optional>

#include "hmdtrack/error.hpp"

namespace hmdtrack {

struct HeadsetFrameReader::Impl {
  struct Event {
    Timestamp timestamp;
    CameraRole role;
    std::uint64_t index;
  };

  RecordingReader recording;
  std::vector<ModelInput> inputs;
  Synchronizer sync;
  std::array<std::size_t, 3> camera{};  // recording camera index per role
  std::vector<std::optional<Preprocessor>> preprocessors;
  std::vector<Event> events;  // every frame of the three cameras, in timestamp order
  std::size_t cursor = 0;
  std::array<Image, 3> images;
  std::uint64_t frames_in = 0;

  static std::int64_t tolerance(const RecordingReader& rec) {
    double rate = 0;
    for (CameraRole role : kHeadsetRoles) rate = std::max(rate, rec.cameras()[rec.camera_for_role(role)].rate_hz);
    return Synchronizer::tolerance_for_rate(rate);
  }

  Impl(const std::filesystem::path& path, const std::vector<ModelInput>& model_inputs, const std::map<CameraRole, CropBox>& crops)
      : recording(path), inputs(model_inputs), sync(tolerance(recording)) {
    if (inputs.size() != kHeadsetRoles.size()) throw Error("HeadsetFrameReader: expected one encoder input per headset role");
    preprocessors.resize(kHeadsetRoles.size());
    for (CameraRole role : kHeadsetRoles) {
      const auto r = static_cast<std::size_t>(role);
      camera[r] = recording.camera_for_role(role);
      const CameraInfo& cam = recording.cameras()[camera[r]];
      std::optional<CropBox> crop;
      if (auto it = crops.find(role); it != crops.end()) crop = it->second;
      preprocessors[r].emplace(inputs[r], cam.width, cam.height, cam.format, crop);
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
      ++frames_in;
    }
  }
};

HeadsetFrameReader::HeadsetFrameReader(const std::filesystem::path& recording, const std::vector<ModelInput>& inputs,
                                       const std::map<CameraRole, CropBox>& crops)
    : impl_(std::make_unique<Impl>(recording, inputs, crops)) {}

HeadsetFrameReader::~HeadsetFrameReader() = default;

bool HeadsetFrameReader::next(SyncedSet& set, const std::array<float*, 3>& out) {
  Impl& d = *impl_;
  std::optional<SyncedSet> next = d.next_set();
  if (!next) return false;
  // Only matched frames are decoded: sync needs timestamps alone.
  for (CameraRole role : kHeadsetRoles) {
    const auto r = static_cast<std::size_t>(role);
    d.recording.read_image(d.camera[r], next->items[r].id, d.images[r]);
    d.preprocessors[r]->run(d.images[r].view(), out[r]);
  }
  set = *next;
  return true;
}

const RecordingReader& HeadsetFrameReader::recording() const { return impl_->recording; }
const std::vector<ModelInput>& HeadsetFrameReader::inputs() const { return impl_->inputs; }
const SyncStats& HeadsetFrameReader::sync_stats() const { return impl_->sync.stats(); }
std::uint64_t HeadsetFrameReader::frames_in() const { return impl_->frames_in; }

}  // namespace hmdtrack

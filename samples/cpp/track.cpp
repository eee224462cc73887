// SPDX-License-Identifier: Apache-2.0
// Tracking a headset with the installed SDK: the three IR cameras in, the avatar code z out, at camera rate.
//
//   track MODEL --recording DIR [--realtime]           a recording, replayed (deterministic, or as if live)
//   track MODEL --v4l2 mouth=/dev/video0 eye_left=/dev/video2 eye_right=/dev/video4 [--size 400x400] [--fps 90]
//
// One line per headset frame on stdout: its capture timestamp (ns), whether it was the neutral hold's, and z.
// Live cameras get the one-second neutral hold a model with a session reference expects (docs/tracker.md):
// show the wearer "relax your face and look straight ahead" until the first result that is not the hold's.
#include <hmdtrack/hmdtrack.hpp>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <memory>
#include <optional>
#include <string>
#include <vector>

using namespace std::chrono_literals;

namespace {

volatile std::sig_atomic_t g_stop = 0;

int usage() {
  std::fprintf(stderr,
               "usage: track MODEL --recording DIR [--realtime]\n"
               "       track MODEL --v4l2 ROLE=DEVICE... [--size WxH] [--fps HZ]\n");
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) return usage();
  const std::string model = argv[1];
  std::string recording, size = "400x400";
  std::vector<std::string> devices;
  bool realtime = false;
  double fps = 90.0;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--recording" && i + 1 < argc) {
      recording = argv[++i];
    } else if (a == "--realtime") {
      realtime = true;
    } else if (a == "--v4l2") {
      while (i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0) devices.emplace_back(argv[++i]);
    } else if (a == "--size" && i + 1 < argc) {
      size = argv[++i];
    } else if (a == "--fps" && i + 1 < argc) {
      fps = std::atof(argv[++i]);
    } else {
      return usage();
    }
  }
  if (recording.empty() == devices.empty()) return usage();

  try {
    hmdtrack::LiveTrackerOptions options;
    std::unique_ptr<hmdtrack::FrameSource> source;
    if (!recording.empty()) {
      hmdtrack::ReplayOptions replay;
      replay.realtime = realtime;
      // Deterministic: every frame, at the tracker's pace (the same run, the same z).
      if (!realtime) options.capture_policy = hmdtrack::DropPolicy::block;
      source = std::make_unique<hmdtrack::ReplaySource>(recording, replay);  // it knows its recording's hold
    } else {
      int width = 0, height = 0;
      if (std::sscanf(size.c_str(), "%dx%d", &width, &height) != 2) return usage();
      std::vector<hmdtrack::V4l2Camera> cameras;
      for (const std::string& d : devices) {
        const auto eq = d.find('=');
        const auto role = eq == std::string::npos ? std::nullopt : hmdtrack::role_from_string(d.substr(0, eq));
        if (!role) return usage();
        hmdtrack::V4l2Camera c;
        c.role = *role;
        c.device = d.substr(eq + 1);
        c.width = width;
        c.height = height;
        c.rate_hz = fps;
        cameras.push_back(c);
      }
      source = std::make_unique<hmdtrack::V4l2Source>(cameras);
    }
    hmdtrack::LiveTracker tracker(std::move(source), model, options);
    const bool live = !devices.empty();
    const auto& session = tracker.manifest().session;
    if (live && session && session->referenced()) {  // the model has a session reference
      std::fprintf(stderr, "hold a neutral face for a second: relax it and look straight ahead\n");
      tracker.hold_neutral_for(1s);  // in the cameras' time, from the first headset frame
    }
    std::signal(SIGINT, [](int) { g_stop = 1; });
    tracker.start();
    hmdtrack::LiveResult r;
    bool holding = false;
    while (!g_stop) {
      const bool done = tracker.finished();  // read before next(): a result may come between the two
      if (!tracker.next(r, done ? 0ns : 100ms)) {
        if (done) break;
        continue;
      }
      if (holding && !r.neutral_hold) std::fprintf(stderr, "neutral hold done\n");
      holding = r.neutral_hold;
      std::printf("%lld %d", static_cast<long long>(r.timestamp), r.neutral_hold ? 1 : 0);
      for (int k = 0; k < r.z_dim; ++k) std::printf(" %.9g", r.z[static_cast<std::size_t>(k)]);
      std::printf("\n");
    }
    tracker.stop();
    const hmdtrack::LiveStats s = tracker.stats();
    std::fprintf(stderr, "frames in: %llu  headset frames out: %llu  capture dropped: %llu\n",
                 static_cast<unsigned long long>(s.frames_in), static_cast<unsigned long long>(s.results),
                 static_cast<unsigned long long>(s.capture_dropped));
    return 0;
  } catch (const std::exception& e) {  // hmdtrack::Error names the file, field or device; the rest, what it can
    std::fprintf(stderr, "track: %s\n", e.what());
    return 1;
  }
}

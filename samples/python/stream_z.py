#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Stream z to an avatar renderer: the headset's V4L2 cameras (or a recording replayed in their place) through the
real-time tracker, each headset frame's z and status sent over UDP as OSC messages.

    .venv/bin/python samples/python/stream_z.py --model models/default --to 127.0.0.1:9000 \\
        --camera mouth=/dev/video0 eye_left=/dev/video2 eye_right=/dev/video4 --size 400x400 --rate 90
    .venv/bin/python samples/python/stream_z.py --model models/default --to 127.0.0.1:9000 \\
        --recording tests/fixtures/sim-real

The receiver gets, per headset frame, `/hmdtrack/z` (the capture timestamp in ns as int64, then z as float32) and
`/hmdtrack/status` (timestamp, confidence, is_valid, latency in ms): docs/tracker.md, "OscSender". A recording is
replayed at its cameras' rate (`--as-fast-as-possible`: every frame, as fast as the tracker takes them). Once a
second a line on stderr says what was sent and dropped; Ctrl-C ends a live stream, a recording's ends with it.
"""

from __future__ import annotations

import argparse
import sys
import time

import hmdtrack


def destination(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"--to expects HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


def open_tracker(args: argparse.Namespace, osc: tuple[str, int]) -> hmdtrack.LiveTracker:
    if args.recording:
        return hmdtrack.LiveTracker.replay(args.recording, args.model, realtime=not args.as_fast_as_possible,
                                           osc=osc)
    width, sep, height = args.size.partition("x")
    if not sep or not width.isdigit() or not height.isdigit():
        raise ValueError(f"--size expects WIDTHxHEIGHT, got {args.size!r}")
    cameras = []
    for spec in args.camera:
        role, sep, device = spec.partition("=")
        if not sep:
            raise ValueError(f"--camera expects ROLE=DEVICE, got {spec!r}")
        cameras.append({"role": role, "device": device, "width": width, "height": height, "format": args.format,
                        "rate_hz": str(args.rate)})
    tracker = hmdtrack.LiveTracker.v4l2(cameras, args.model, osc=osc)
    if tracker.session_reference and args.neutral_hold > 0:
        print(f"hold a neutral face for {args.neutral_hold:g} s: relax it and look straight ahead", file=sys.stderr)
        tracker.hold_neutral_for(args.neutral_hold)  # in the cameras' time, from the first headset frame
    return tracker


def stream(tracker: hmdtrack.LiveTracker, report_every_s: float = 1.0) -> dict:
    """Runs the tracker until its source ends (or Ctrl-C): its OSC sink sends every result; this loop only takes
    them in order and reports. Returns the tracker's stats."""
    tracker.start()
    sent = 0
    next_report = time.monotonic() + report_every_s
    try:
        for result in hmdtrack.dispatch.results(tracker, poll_s=0.1):  # every result in order, until the end
            sent += 1
            if time.monotonic() >= next_report:
                s = tracker.stats
                print(f"sent {sent} headset frames, dropped {s['capture_dropped']} camera frames, "
                      f"latency {result.latency_ns / 1e6:.2f} ms", file=sys.stderr)
                next_report += report_every_s
    except KeyboardInterrupt:
        pass
    finally:
        tracker.stop()
    return tracker.stats


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="model package folder")
    ap.add_argument("--to", required=True, metavar="HOST:PORT", help="where the OSC messages go")
    source = ap.add_mutually_exclusive_group(required=True)
    source.add_argument("--camera", nargs="+", metavar="ROLE=DEVICE", help="the three headset cameras")
    source.add_argument("--recording", help="a recording replayed in the cameras' place")
    ap.add_argument("--size", default="400x400", help="the cameras' frame size (default 400x400)")
    ap.add_argument("--format", default="gray8", choices=["gray8", "gray16", "yuyv"])
    ap.add_argument("--rate", type=float, default=90.0, help="the cameras' frame rate in Hz (default 90)")
    ap.add_argument("--neutral-hold", type=float, default=1.0, metavar="SECONDS",
                    help="live cameras: the wearer's neutral hold at the start (a recording has its own)")
    ap.add_argument("--as-fast-as-possible", action="store_true", help="a recording: every frame, unpaced")
    args = ap.parse_args()
    try:
        tracker = open_tracker(args, destination(args.to))
        stats = stream(tracker)
    except (ValueError, hmdtrack.Error) as e:
        print(f"stream_z: {e}", file=sys.stderr)
        return 1
    print(f"done: {stats['results']} headset frames sent to {args.to}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

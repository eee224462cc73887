#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Live tracking from an OAK's cameras (Luxonis depthai 3): three mono IR sensors on the headset, one per role,
z printed (and streamed by OSC) at camera rate.

    .venv/bin/python samples/python/oak_capture.py --model models/default \\
        --camera mouth=CAM_A eye_left=CAM_B eye_right=CAM_C --size 400x400 --fps 90 [--osc 127.0.0.1:9000]

The wearer holds a neutral face for the first --neutral-hold seconds (a model with a session reference centres
the eyes on it). Ctrl-C stops. One line per headset frame on stdout: its capture timestamp (ns, the host's
monotonic clock), 1 while in the neutral hold, then z. Needs `pip install 'hmdtrack[oak]'`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from typing import TextIO

import hmdtrack
from hmdtrack.oak import OakFeeder, open_oak


def stream(tracker: hmdtrack.LiveTracker, queues: Mapping, out: TextIO = sys.stdout) -> dict:
    """Feeds `tracker` from the depthai queues until they close (or Ctrl-C), one line of z per headset frame to
    `out` from the tracker's dispatcher thread; returns the tracker's stats."""
    def on_z(result: hmdtrack.LiveResult) -> None:
        print(result.timestamp, int(result.neutral_hold), " ".join(f"{v:.9g}" for v in result.z), file=out)

    dispatcher = tracker.on_result(on_z)
    tracker.start()
    feeder = OakFeeder(tracker, queues).start()
    try:
        while not feeder.join(0.5):  # raises what stopped the feeding (a frame not of the declared camera)
            pass
    except KeyboardInterrupt:
        feeder.stop()  # ends the stream: what was captured is still tracked
    dispatcher.join()
    tracker.stop()
    return tracker.stats


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="model package folder")
    ap.add_argument("--camera", nargs="+", metavar="ROLE=SOCKET", required=True,
                    help="each headset camera's board socket: mouth=CAM_A eye_left=CAM_B eye_right=CAM_C")
    ap.add_argument("--size", default="400x400", help="capture size WIDTHxHEIGHT (GRAY8)")
    ap.add_argument("--fps", type=float, default=90.0)
    ap.add_argument("--neutral-hold", type=float, default=1.0, metavar="SECONDS",
                    help="the wearer's neutral hold at the start, for a model with a session reference")
    ap.add_argument("--osc", metavar="HOST:PORT", help="also stream z by OSC (/hmdtrack/z)")
    args = ap.parse_args()
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
        sockets = dict(item.split("=", 1) for item in args.camera)
        osc = None
        if args.osc:
            host, port = args.osc.rsplit(":", 1)
            osc = (host, int(port))
    except ValueError:
        print("oak_capture: --size WIDTHxHEIGHT, --camera ROLE=SOCKET ..., --osc HOST:PORT", file=sys.stderr)
        return 2
    try:
        cameras = [{"role": role, "width": str(width), "height": str(height), "rate_hz": str(args.fps)}
                   for role in sockets]
        # realtime: a full capture queue drops its oldest frame (counted) rather than holding the cameras back.
        tracker = hmdtrack.LiveTracker.push_source(cameras, args.model, realtime=True, osc=osc)
        pipeline, queues = open_oak(sockets, width, height, args.fps)
    except hmdtrack.Error as e:
        print(f"oak_capture: {e}", file=sys.stderr)
        return 1
    if tracker.session_reference and args.neutral_hold > 0:
        print(f"hold a neutral face for {args.neutral_hold:g} s: relax it and look straight ahead", file=sys.stderr)
        tracker.hold_neutral_for(args.neutral_hold)  # in the cameras' time, from the first headset frame
    try:
        s = stream(tracker, queues)
    finally:
        pipeline.stop()
    print(f"frames in: {s['frames_in']}  headset frames out: {s['results']}  dropped: {s['capture_dropped']} "
          f"(capture queue), {sum(s['sync']['unmatched'])} (unmatched)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

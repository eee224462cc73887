#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Your own camera code feeding the tracker: each IR frame pushed as a numpy array with its capture timestamp,
z delivered to a callback at camera rate.

A headset's camera stack (its HAL, a vendor SDK, depthai for an OAK) hands over frames on threads of its own;
this sample stands one in with a recording's frames, pushed in capture order from a thread as the cameras
would deliver them. Replace `camera_frames` with your driver's callback and keep the rest.

    .venv/bin/python samples/python/push_camera.py --model models/default --recording tests/fixtures/sim-real

One line per headset frame on stdout: its capture timestamp (ns), 1 if it was the neutral hold's, and z.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Iterator

import hmdtrack
import numpy as np


def camera_frames(recording: str) -> Iterator[tuple[str, np.ndarray, int]]:
    """(role, image, capture timestamp in ns) of the three headset cameras, in capture order."""
    reader = hmdtrack.RecordingReader(recording)
    frames = []
    for role in hmdtrack.ROLES:
        camera = reader.camera_for_role(role)
        frames += [(int(t), role, camera, k) for k, t in enumerate(reader.timestamps(camera))]
    for t, role, camera, k in sorted(frames):
        yield role, reader.read_image(camera, k), t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="model package folder")
    ap.add_argument("--recording", required=True, help="a recording standing in for the cameras")
    ap.add_argument("--neutral-hold", type=float, metavar="SECONDS",
                    help="the wearer's neutral hold at the start, for a model with a session reference (default: the "
                         "recording's own hold, which live cameras would not have; 1 s for a recording without one)")
    args = ap.parse_args()

    reader = hmdtrack.RecordingReader(args.recording)
    if args.neutral_hold is None:  # the stand-in's wearer held a neutral face this long (hmdtrack.yaml's metadata)
        # The hold is timed from the first headset frame, which is no earlier than every camera's first frame
        # (and within the cameras' skew of it; the recording's hold ends half a frame period after its last frame).
        first = max(int(reader.timestamps(reader.camera_for_role(r))[0]) for r in hmdtrack.ROLES)
        end = reader.neutral_hold_end
        args.neutral_hold = (end - first) / 1e9 if end is not None else 1.0
    # What the cameras deliver: role, size and rate (gray8 frames here: uint8 arrays; uint16 ones are gray16).
    cameras = [{"role": c.role, "width": str(c.width), "height": str(c.height), "rate_hz": str(c.rate_hz)}
               for c in reader.cameras if c.role in hmdtrack.ROLES]
    # realtime=False: a full queue makes push() wait instead of dropping (a recording can be pushed faster
    # than the tracker runs; live cameras would use realtime=True, the default).
    tracker = hmdtrack.LiveTracker.push_source(cameras, args.model, realtime=False)
    if tracker.session_reference and args.neutral_hold > 0:
        print(f"hold a neutral face for {args.neutral_hold:g} s: relax it and look straight ahead", file=sys.stderr)
        tracker.hold_neutral_for(args.neutral_hold)  # in the cameras' time, from the first headset frame

    holding = False

    def on_z(result: hmdtrack.LiveResult) -> None:  # on a Python thread of its own, in order
        nonlocal holding
        if holding and not result.neutral_hold:
            print("neutral hold done", file=sys.stderr)
        holding = result.neutral_hold
        print(result.timestamp, int(result.neutral_hold), " ".join(f"{v:.9g}" for v in result.z))

    dispatcher = tracker.on_result(on_z)
    tracker.start()

    def camera_thread() -> None:
        for role, image, t in camera_frames(args.recording):
            # Zero-copy: the array is kept alive until the pipeline lets go of it. False: not taken (counted).
            tracker.push(role, image, t)

    cameras_thread = threading.Thread(target=camera_thread)
    cameras_thread.start()
    cameras_thread.join()
    # The cameras are done (a live session would run until the headset comes off): the stream ends, and the
    # dispatcher returns once every frame pushed has gone through and every result has reached the callback.
    tracker.end_of_stream()
    dispatcher.join()
    tracker.stop()
    s = tracker.stats
    print(f"frames in: {s['frames_in']}  headset frames out: {s['results']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

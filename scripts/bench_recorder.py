#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""How fast the Recorder writes headset frames (`hmdtrack record`; docs/performance.md): a recording's frames
pushed into a lossless push-source Recorder as fast as it takes them, frames written per second against the
3 × 90 Hz a headset needs.

    .venv/bin/python scripts/bench_recorder.py --recording REC [--sets 300] [--json]

REC: a recording of the cameras' size (`hmdtrack simulate --size 400x400 ...`); its images are cycled.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import hmdtrack


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recording", required=True)
    ap.add_argument("--sets", type=int, default=300, help="headset frames (three images each) to write")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    reader = hmdtrack.RecordingReader(args.recording)
    cams = [c for c in reader.cameras if c.role in hmdtrack.ROLES]
    images = {c.role: [reader.read_image(reader.camera_for_role(c.role), k)
                       for k in range(min(30, len(reader.timestamps(reader.camera_for_role(c.role)))))] for c in cams}
    period = 11_111_111  # 90 Hz
    with tempfile.TemporaryDirectory() as tmp:
        recorder = hmdtrack.Recorder.push_source(
            [{"role": c.role, "width": str(c.width), "height": str(c.height), "rate_hz": "90"} for c in cams],
            f"{tmp}/bench", lossless=True)
        recorder.start()
        start = time.perf_counter()
        for k in range(args.sets):
            for c in cams:
                frames = images[c.role]
                recorder.push(c.role, frames[k % len(frames)], 1_000_000_000 + k * period)
        recorder.end_of_stream()
        recorder.wait(600.0)
        elapsed = time.perf_counter() - start
        recorder.stop()
        written = recorder.stats["written"]
    out = {"recording": args.recording, "size": f"{cams[0].width}x{cams[0].height}", "cameras": len(cams),
           "frames": written, "seconds": round(elapsed, 3), "frames_per_s": round(written / elapsed, 1),
           "needed_per_s": 90 * len(cams), "headroom": round(written / elapsed / (90 * len(cams)), 2)}
    print(json.dumps(out) if args.json else
          f"{written} frames of {out['size']} in {elapsed:.2f} s: {out['frames_per_s']} frames/s, "
          f"{out['headroom']}x the {out['needed_per_s']} /s of {len(cams)} cameras at 90 Hz")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

# SPDX-License-Identifier: Apache-2.0
"""Writes a small procedural headset recording: a test pattern, not a face.

Until the headset simulator (issue #3) exists, the bundled fixture tests/fixtures/pattern-real is made
by this script. Each camera sees a smooth IR-like vignette with a moving dark disc (the eyes' pupil,
driven by a gaze signal, with a blink closing a lid) or a dark ellipse whose height follows a
jaw-open signal (the mouth), plus sensor noise. Timestamps carry per-camera jitter and a constant
phase offset, and a few frames are dropped, so replay exercises synchronization. The pattern
parameters are written as ground truth (groundtruth/pattern.csv).

    python tests/tools/pattern_recording.py --out DIR [--frames N] [--seed S]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import hmdtrack
import numpy as np

RATE_HZ = 90.0
PERIOD_NS = round(1e9 / RATE_HZ)
T0_NS = 1_000_000_000_000
SIZES = {"mouth": (96, 80), "eye_left": (80, 80), "eye_right": (80, 80)}  # width, height
PHASE_NS = {"mouth": 0, "eye_left": 200_000, "eye_right": -150_000}
JITTER_NS = 300_000
# (role, frame) pairs that the "camera" drops: a gap in data.csv, not a black image.
DROPPED = {("eye_right", 20), ("mouth", 33)}


def signals(frames: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    t = np.arange(frames) / RATE_HZ
    phase = rng.uniform(0, 2 * np.pi, 3)
    blink = np.clip(1.0 - np.abs(t - t[frames // 2]) / 0.05, 0.0, 1.0)  # one 100 ms blink mid-way
    return {
        "gaze_x": 0.5 * np.sin(2 * np.pi * 1.3 * t + phase[0]),
        "gaze_y": 0.3 * np.sin(2 * np.pi * 0.7 * t + phase[1]),
        "blink": blink,
        "jaw_open": 0.5 + 0.5 * np.sin(2 * np.pi * 2.1 * t + phase[2]),
    }


def vignette(w: int, h: int) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w]
    r2 = ((x - w / 2) / w) ** 2 + ((y - h / 2) / h) ** 2
    return 170.0 * np.exp(-2.0 * r2) + 30.0


def eye_image(w: int, h: int, gx: float, gy: float, blink: float, rng: np.random.Generator) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w]
    img = vignette(w, h)
    cx, cy = w / 2 + gx * w / 4, h / 2 + gy * h / 4
    iris = ((x - cx) ** 2 + (y - cy) ** 2) < (0.22 * w) ** 2
    pupil = ((x - cx) ** 2 + (y - cy) ** 2) < (0.09 * w) ** 2
    img = np.where(iris, img * 0.6, img)
    img = np.where(pupil, 12.0, img)
    lid = y < blink * h  # the lid comes down from the top
    img = np.where(lid, 150.0, img)
    return img + rng.normal(0, 4.0, img.shape)


def mouth_image(w: int, h: int, jaw: float, rng: np.random.Generator) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w]
    img = vignette(w, h)
    ry = 0.05 * h + 0.25 * h * jaw
    opening = ((x - w / 2) / (0.3 * w)) ** 2 + ((y - h / 2) / ry) ** 2 < 1.0
    img = np.where(opening, 20.0, img)
    return img + rng.normal(0, 4.0, img.shape)


def write(out: Path, frames: int = 45, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    s = signals(frames, rng)
    info = hmdtrack.RecordingInfo()
    info.domain = "real"
    info.headset_id = "pattern-0"
    info.metadata = {"generator": "tests/tools/pattern_recording.py", "seed": str(seed), "frames": str(frames),
                     "note": "procedural test pattern, not a face; replaced by the simulator (issue #3)"}
    with hmdtrack.RecordingWriter(str(out), info) as writer:
        cams = {}
        for role in hmdtrack.ROLES:
            cam = hmdtrack.CameraInfo()
            cam.role = role
            cam.width, cam.height = SIZES[role]
            cam.rate_hz = RATE_HZ
            cam.intrinsics = [0.9 * cam.width, 0.9 * cam.width, cam.width / 2, cam.height / 2]
            cam.distortion = [0.0, 0.0, 0.0, 0.0]
            cams[role] = writer.add_camera(cam)
        for i in range(frames):
            for role in hmdtrack.ROLES:
                if (role, i) in DROPPED:
                    continue
                w, h = SIZES[role]
                if role == "mouth":
                    img = mouth_image(w, h, s["jaw_open"][i], rng)
                else:
                    sign = 1.0 if role == "eye_left" else -1.0  # the eyes converge a little
                    img = eye_image(w, h, s["gaze_x"][i] + 0.05 * sign, s["gaze_y"][i], s["blink"][i], rng)
                t = T0_NS + i * PERIOD_NS + PHASE_NS[role] + int(rng.integers(-JITTER_NS, JITTER_NS + 1))
                writer.write_frame(cams[role], t, np.clip(np.rint(img), 0, 255).astype(np.uint8))
        names = list(s)
        times = np.array([T0_NS + i * PERIOD_NS for i in range(frames)], dtype=np.int64)
        writer.write_groundtruth("pattern", names, times, np.stack([s[n] for n in names], axis=1))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=45)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    write(args.out, args.frames, args.seed)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

# SPDX-License-Identifier: Apache-2.0
"""An independent pure-Python reading of the pipeline, used only to check the C++ core:
timestamps matched by brute force, OpenCV's Python resize, onnxruntime-python, numpy for z = A y + b."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort

ROLES = ("mouth", "eye_left", "eye_right")


def read_csv_timestamps(cam_dir: Path) -> list[tuple[int, str]]:
    rows = []
    for line in (cam_dir / "data.csv").read_text().splitlines()[1:]:
        t, name = line.split(",")
        rows.append((int(t), name))
    return rows


def camera_dirs(recording: Path) -> dict[str, Path]:
    dirs = {}
    for cam in sorted((recording / "mav0").iterdir()):
        for line in (cam / "sensor.yaml").read_text().splitlines():
            if line.startswith("role:"):
                dirs[line.split(":")[1].strip()] = cam
    return dirs


def complete_sets(recording: Path, rate_hz: float = 90.0) -> list[dict[str, tuple[int, str]]]:
    """Every mouth frame that has, for each eye, a frame within half a period (and no nearer mouth frame
    competing for it: frames are paired to their nearest neighbour, which for these steady-rate
    streams is what the streaming synchronizer does)."""
    tol = round(0.5e9 / rate_hz)
    dirs = camera_dirs(recording)
    rows = {r: read_csv_timestamps(dirs[r]) for r in ROLES}
    sets = []
    for t, name in rows["mouth"]:
        chosen = {"mouth": (t, name)}
        for r in ("eye_left", "eye_right"):
            near = [row for row in rows[r] if abs(row[0] - t) <= tol]
            if near:
                chosen[r] = min(near, key=lambda row: abs(row[0] - t))
        if len(chosen) == 3:
            sets.append(chosen)
    return sets


def preprocess(image: np.ndarray, width: int, height: int, mean: float, std: float) -> np.ndarray:
    x = (image.astype(np.float32) / 255.0 - mean) / std
    if x.shape != (height, width):
        shrinking = x.shape[0] >= height and x.shape[1] >= width
        x = cv2.resize(x, (width, height), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)
    return x.astype(np.float32)


def run(recording: Path, model: Path) -> list[tuple[int, np.ndarray]]:
    manifest = json.loads((model / "manifest.json").read_text())
    inputs = {i["role"]: i for i in manifest["inputs"]}
    session = ort.InferenceSession(str(model / manifest["encoder"]["file"]), providers=["CPUExecutionProvider"])
    A = np.load(model / manifest["regressor"]["A"]["file"]).astype(np.float64)
    b = np.load(model / manifest["regressor"]["b"]["file"]).astype(np.float64)
    dirs = camera_dirs(recording)
    # A session-normalized encoder (docs/model-package.md): the running means of each image's transformed
    # version and its square over the frames so far, fed with every frame and updated from its output.
    stats = manifest.get("session")
    sums = {r: (0.0, 0.0) for r in ROLES}
    # With a session reference (docs/model-package.md): the referenced images are centred on the mean of the
    # recording's neutral hold so far (the sets stamped before its metadata's neutral_hold_end_ns: one hold, at
    # the recording's start) once it has a frame.
    referenced = stats.get("reference") if stats else None
    hold = re.search(r'^\s+neutral_hold_end_ns: "(-?\d+)"$', (recording / "hmdtrack.yaml").read_text(), re.MULTILINE)
    hold_end = int(hold.group(1)) if hold else None
    held, reference = 0, {r: 0.0 for r in ROLES}
    out = []
    for n, s in enumerate(complete_sets(recording)):
        feed = {}
        for r in ROLES:
            img = cv2.imread(str(dirs[r] / "data" / s[r][1]), cv2.IMREAD_UNCHANGED)
            i = inputs[r]
            x = preprocess(img, i["width"], i["height"], i["normalization"]["mean"], i["normalization"]["std"])
            feed[i["name"]] = x[None, None]
            if stats:
                names = stats["inputs"][r]
                feed[names["mean"]] = np.broadcast_to(sums[r][0] / max(n, 1), x[None, None].shape).astype(np.float32)
                feed[names["square"]] = np.broadcast_to(sums[r][1] / max(n, 1), x[None, None].shape).astype(np.float32)
        if stats:
            feed[stats["frames"]] = np.array([n], np.float32)
        if referenced:
            for r, name in referenced["inputs"].items():
                shape = feed[inputs[r]["name"]].shape
                feed[name] = np.broadcast_to(reference[r] / max(held, 1), shape).astype(np.float32)
            feed[referenced["weight"]] = np.array([1.0 if held else 0.0], np.float32)
        wanted = [manifest["encoder"]["outputs"]["mu"]] + ([stats["inputs"][r]["transformed"] for r in ROLES]
                                                           if stats else [])
        mu, *transformed = session.run(wanted, feed)
        neutral = hold_end is not None and s["mouth"][0] < hold_end
        for r, h in zip(ROLES, transformed):
            h = h.astype(np.float64)
            sums[r] = (sums[r][0] + h, sums[r][1] + h * h)
            if neutral:
                reference[r] = reference[r] + h
        held += neutral
        out.append((s["mouth"][0], A @ mu[0].astype(np.float64) + b))
    return out

# SPDX-License-Identifier: Apache-2.0
"""Training and evaluation data: headset frames from recordings, preprocessed by the C++ core
(hmdtrack.HeadsetFrames) exactly as the runtime feeds its encoder, with their ground-truth z."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import hmdtrack
import numpy as np

ROLES = hmdtrack.ROLES


@dataclass
class FrameSet:
    """N headset frames of one or more recordings."""

    inputs: dict[str, np.ndarray]   # role -> float32 [N, 1, H, W]
    z: np.ndarray                   # float32 [N, Z]; NaN where no ground truth
    real: np.ndarray                # bool [N]: R of §5.1 (True: real headset frames)
    timestamps: np.ndarray          # int64 [N], of each headset frame
    recording: np.ndarray           # int32 [N], index into `recordings`
    recordings: list[str]
    neutral: np.ndarray             # bool [N]: of its session's neutral hold (metadata neutral_hold_end_ns)

    def __len__(self) -> int:
        return len(self.timestamps)


def match_groundtruth(frame_times: np.ndarray, truth_times: np.ndarray, tolerance_ns: int) -> np.ndarray:
    """Index of the ground-truth row nearest each frame time, -1 where none is within tolerance."""
    if len(truth_times) == 0:
        return np.full(len(frame_times), -1)
    pos = np.clip(np.searchsorted(truth_times, frame_times), 1, len(truth_times) - 1)
    before, after = truth_times[pos - 1], truth_times[pos]
    nearest = np.where(np.abs(frame_times - before) <= np.abs(after - frame_times), pos - 1, pos)
    ok = np.abs(truth_times[nearest] - frame_times) <= tolerance_ns
    return np.where(ok, nearest, -1)


def load_recordings(paths: list[str | Path], inputs: list[dict], z_dim: int = 256) -> FrameSet:
    """Every complete headset frame of each recording, with z where the recording has z.csv."""
    tensors = {r: [] for r in ROLES}
    zs, real, times, rec_index, neutral = [], [], [], [], []
    for k, path in enumerate(paths):
        reader = hmdtrack.RecordingReader(str(path))
        domain = reader.info.domain
        hold_end = reader.neutral_hold_end
        frames = list(hmdtrack.HeadsetFrames(str(path), inputs))
        t = np.array([f["timestamp"] for f in frames], np.int64)
        neutral.append(t < hold_end if hold_end is not None else np.zeros(len(t), bool))
        z = np.full((len(frames), z_dim), np.nan, np.float32)
        if reader.has_groundtruth("z.csv"):
            cols, truth_t, truth = reader.read_groundtruth("z")
            if len(cols) != z_dim:
                raise hmdtrack.Error(f"{path}/groundtruth/z.csv: {len(cols)} columns, the model's z has {z_dim}")
            rate = max(c.rate_hz for c in reader.cameras if c.role in ROLES)
            idx = match_groundtruth(t, truth_t, hmdtrack.tolerance_for_rate(rate))
            z[idx >= 0] = truth[idx[idx >= 0]]
        sizes = {i["role"]: (i["height"], i["width"]) for i in inputs}
        for r in ROLES:
            tensors[r].append(np.stack([f["inputs"][r] for f in frames])[:, None] if frames else
                              np.zeros((0, 1, *sizes[r]), np.float32))
        zs.append(z)
        real.append(np.full(len(frames), domain == "real"))
        times.append(t)
        rec_index.append(np.full(len(frames), k, np.int32))
    return FrameSet({r: np.concatenate(tensors[r]) for r in ROLES}, np.concatenate(zs), np.concatenate(real),
                    np.concatenate(times), np.concatenate(rec_index), [str(p) for p in paths],
                    np.concatenate(neutral))

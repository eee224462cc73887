# SPDX-License-Identifier: Apache-2.0
"""Evaluation of model packages on a recording with ground-truth z, through the C++ runtime path."""

from __future__ import annotations

from pathlib import Path

import hmdtrack
import numpy as np

from .data import match_groundtruth
from .sim.avatar import AvatarCode
from .sim.expression import NAMES


def scores(z_true: np.ndarray, z_pred: np.ndarray) -> dict:
    """NMSE = mean over dimensions of MSE_d / Var_d(z_true); r2 = 1 − NMSE; and the median per-dimension R²."""
    var = z_true.var(axis=0)
    keep = var > 0
    nmse_d = ((z_pred - z_true) ** 2).mean(axis=0)[keep] / var[keep]
    return {"nmse": float(nmse_d.mean()), "r2": float(1 - nmse_d.mean()),
            "per_dim_r2_median": float(np.median(1 - nmse_d))}


def running_mean(x: np.ndarray) -> np.ndarray:
    """Row t: the mean of rows 0..t (what a session's statistics are at frame t, causally)."""
    return np.cumsum(x, axis=0) / np.arange(1, len(x) + 1)[:, None]


def z_r2_one_parameter_replaced(expression: np.ndarray, replacement: np.ndarray) -> dict:
    """For each facial parameter, r2 (`scores`) of the simulator's avatar map of `expression` [N, P]
    against the same map with that one parameter's column taken from `replacement` ([N, P], or [P]: one
    value throughout; clipped to the parameter's range) and the others exact: what z keeps when that
    parameter alone is read as `replacement` has it."""
    avatar = AvatarCode()
    z = avatar(expression)
    replacement = np.broadcast_to(replacement, expression.shape)
    out = {}
    for j, name in enumerate(NAMES):
        s = expression.copy()
        s[:, j] = np.clip(replacement[:, j], avatar.low[j], avatar.high[j])
        out[name] = scores(z, avatar(s))["r2"]
    return out


def evaluate(models: list[str], recording: str, int8: bool = False) -> dict:
    """Scores of each package (and, with `int8`, of its int8 encoder where it has one: `"encoder":
    "int8"`) on a recording with groundtruth/z.csv, through the C++ Tracker."""
    reader = hmdtrack.RecordingReader(recording)
    if not reader.has_groundtruth("z.csv"):
        unlisted = (Path(recording) / "groundtruth" / "z.csv").is_file()
        raise hmdtrack.Error(f"{recording}: no groundtruth/z.csv to evaluate against" + (
            " (the file is there, but hmdtrack.yaml's groundtruth does not list it)" if unlisted else ""))
    _, truth_t, truth = reader.read_groundtruth("z")
    rate = max(c.rate_hz for c in reader.cameras if c.role in hmdtrack.ROLES)
    out = {"recording": recording, "domain": reader.info.domain, "frames": 0, "models": []}
    runs = [(path, False) for path in models]
    if int8:
        runs += [(path, True) for path in models if hmdtrack.ModelPackage.load(path).has_int8]
    for path, quantized in runs:
        # The runtime: sync, preprocessing, ONNX Runtime, A.
        tracker = hmdtrack.Tracker(recording, path, int8=quantized)
        results = list(tracker)
        t = np.array([r.timestamp for r in results], np.int64)
        idx = match_groundtruth(t, truth_t, hmdtrack.tolerance_for_rate(rate))
        ok = idx >= 0
        pred = np.stack([r.z for r in results])[ok].astype(np.float64)
        out["frames"] = int(ok.sum())
        out["models"].append({"path": path, "name": tracker.model_name, "trained": tracker.model_trained,
                              "encoder": "int8" if quantized else "float", **scores(truth[idx[ok]], pred)})
    return out


def evaluate_recordings(models: list[str], recordings: list[str], int8: bool = False) -> dict:
    """`evaluate` on each recording, and each model's scores averaged over them: one person and one
    session decide little (models/README.md). {"recordings": [evaluate's report per recording],
    "frames": their sum, "models": [{path, name, trained, encoder, the means of nmse, r2 and
    per_dim_r2_median, "r2_by_recording"}]}, the models in evaluate's order."""
    reports = [evaluate(models, r, int8) for r in recordings]
    means = []
    for k, first in enumerate(reports[0]["models"]):
        runs = [rep["models"][k] for rep in reports]
        means.append({**{key: first[key] for key in ("path", "name", "trained", "encoder")},
                      **{key: float(np.mean([m[key] for m in runs])) for key in ("nmse", "r2", "per_dim_r2_median")},
                      "r2_by_recording": [m["r2"] for m in runs]})
    return {"recordings": reports, "frames": sum(rep["frames"] for rep in reports), "models": means}

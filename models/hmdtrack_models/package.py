# SPDX-License-Identifier: Apache-2.0
"""Writes model packages (docs/model-package.md). Reading and validating them is the C++ core's job
(``hmdtrack.ModelPackage.load``), which every writer here calls on what it wrote."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

FORMAT = "hmdtrack-model-package"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
ENCODER_FILE = "encoder.onnx"
REGRESSOR_A_FILE = "regressor_A.npy"
REGRESSOR_B_FILE = "regressor_b.npy"
MU_OUTPUT = "mu_y"
LOG_SIGMA_OUTPUT = "log_sigma_y"


SESSION_FRAMES_INPUT = "session_frames"


SESSION_REFERENCE_WEIGHT_INPUT = "session_reference_weight"


def session_names(roles: list[str], reference: tuple[str, ...] = ()) -> dict:
    """The manifest's `session` block of a session-normalized encoder whose images are fed under their
    roles' names (docs/model-package.md): per role the graph inputs of the image's running statistics
    and the graph output of its transformed image; the input of the number of earlier frames; with
    `reference` roles, the graph inputs of their session reference and of its weight."""
    names = {"frames": SESSION_FRAMES_INPUT,
             "inputs": {role: {"mean": f"{role}_session_mean", "square": f"{role}_session_square",
                               "transformed": f"{role}_transformed"} for role in roles}}
    if reference:
        names["reference"] = {"weight": SESSION_REFERENCE_WEIGHT_INPUT,
                              "inputs": {role: f"{role}_session_reference" for role in roles if role in reference}}
    return names


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def file_entry(root: Path, name: str) -> dict:
    return {"file": name, "sha256": sha256(root / name)}


def write_regressor(root: Path, A: np.ndarray, b: np.ndarray) -> None:
    """Writes A [z, y] and b [z] as float32 .npy files, the part that is replaced per avatar."""
    A = np.ascontiguousarray(A, dtype="<f4")
    b = np.ascontiguousarray(b, dtype="<f4")
    if A.ndim != 2 or b.shape != (A.shape[0],):
        raise ValueError(f"regressor: A must be [z, y] and b [z], got {A.shape} and {b.shape}")
    np.save(root / REGRESSOR_A_FILE, A)
    np.save(root / REGRESSOR_B_FILE, b)


def write_manifest(root: Path, *, name: str, trained: bool, description: str, inputs: list[dict],
                   y_dim: int, z_dim: int, producer: dict, int8_file: str | None = None,
                   session: dict | None = None) -> Path:
    """Writes manifest.json for the files already in `root`, with their sha256."""
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "name": name,
        "trained": trained,
        "description": description,
        "encoder": {**file_entry(root, ENCODER_FILE), "outputs": {"mu": MU_OUTPUT, "log_sigma": LOG_SIGMA_OUTPUT}},
        "inputs": inputs,
        "latent": {"y": y_dim, "z": z_dim},
        "regressor": {"A": file_entry(root, REGRESSOR_A_FILE), "b": file_entry(root, REGRESSOR_B_FILE)},
        "producer": producer,
    }
    if int8_file is not None:
        manifest["encoder_int8"] = file_entry(root, int8_file)
    if session is not None:
        manifest["session"] = session
    path = root / MANIFEST
    path.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return path

# SPDX-License-Identifier: Apache-2.0
"""Modality translation (paper Fig. 11): headset frames of one modality encoded by E and decoded by
D(y, R) both as their own modality and as the other one. If the VAE has learned a code y common to
both, the translated images show the same expression — the property §5.1's A relies on."""

from __future__ import annotations

from pathlib import Path

import cv2
import hmdtrack
import numpy as np
import torch

from .data import ROLES, load_recordings
from .train import load_checkpoint

TILE = 96  # pixels per image in the grid


def _tile(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """x mapped from [lo, hi] to 0-255, resized to the grid's tile."""
    p = np.clip((x - lo) / (hi - lo) * 255.0, 0, 255).astype(np.uint8)
    return cv2.resize(p, (TILE, TILE), interpolation=cv2.INTER_NEAREST if p.shape[0] < TILE else cv2.INTER_AREA)


def translate(checkpoint: str | Path, recording: str | Path, out: str | Path, frames: int = 6) -> Path:
    """Writes a grid: per frame, a row of the three inputs, then their reconstruction in their own
    modality, then their translation into the other modality. With the encoder's log high-pass the
    rows show images as the encoder sees them (log high-passed), the input row's too."""
    if frames < 1:
        raise ValueError(f"translate: --frames must be at least 1, got {frames}")
    out = Path(out)
    if not out.parent.is_dir():
        raise hmdtrack.Error(f"{out}: cannot write the image: no folder {out.parent}")
    model, config, _ = load_checkpoint(checkpoint)
    if config.baseline:
        raise hmdtrack.Error(f"{checkpoint}: the synthetic-only baseline has no decoder to translate with")
    data = load_recordings([str(recording)], config.inputs(), config.z_dim)
    if len(data) == 0:
        raise hmdtrack.Error(f"{recording}: no complete headset frames")
    real = bool(data.real[0])
    pick = np.linspace(0, len(data) - 1, min(frames, len(data))).round().astype(int)
    H = {r: torch.from_numpy(data.inputs[r][pick]) for r in ROLES}
    R_own = torch.full((len(pick),), float(real))
    enc = model.encoder
    with torch.no_grad():
        if enc.session_normalization:  # the recording is one session: every frame is encoded, as at run time
            session = enc.session_inputs({r: torch.from_numpy(data.inputs[r]) for r in ROLES},
                                         torch.from_numpy(data.neutral))  # the recording's neutral hold
            shown = {r: x[torch.from_numpy(pick)] for r, x in session.items()}  # D's units too
            mu, _ = enc.encode_standardized(shown)
        else:
            mu, _ = enc(*(H[r] for r in ROLES), R=R_own)
        # D decodes standardized images (HeadsetEncoder.standardize): undone with the statistics of
        # the modality decoded to, so the other modality's row shows its own light.
        k_own, k_other = int(real), 1 - int(real)

        def undo(images, k):
            stats = {r: model.target_statistics(r, k) for r in ROLES}
            return {r: images[r] * stats[r][1] + stats[r][0] for r in ROLES}

        own = undo(model.decoder(mu, R_own), k_own)
        other = undo(model.decoder(mu, 1 - R_own), k_other)
        if not enc.session_normalization:
            shown = {r: enc.input_transform(H[r], r) for r in ROLES}
    if enc.highpass_sigma > 0 or enc.session_normalization:  # no fixed range: each camera's from its inputs
        ranges = {r: tuple(np.percentile(shown[r].numpy(), (1, 99))) for r in ROLES}
    else:  # the normalized inputs' range, intensities 0-1
        norm = config.inputs()[0]
        ranges = {r: (-norm["mean"] / norm["std"], (1 - norm["mean"]) / norm["std"]) for r in ROLES}
    rows = []
    for i in range(len(pick)):
        for images in (shown, own, other):
            rows.append(np.hstack([_tile(images[r][i, 0].numpy(), *ranges[r]) for r in ROLES]))
        rows.append(np.full((4, TILE * len(ROLES)), 255, np.uint8))
    grid = np.vstack(rows[:-1])
    labels = ["input (" + ("real" if real else "synthetic") + ")", "decoded as " + ("real" if real else "synthetic"),
              "decoded as " + ("synthetic" if real else "real")]
    legend = np.full((18 * len(labels), grid.shape[1]), 255, np.uint8)
    for k, text in enumerate(labels):
        cv2.putText(legend, f"row {k + 1}: {text}", (4, 13 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 0, 1)
    if not cv2.imwrite(str(out), np.vstack([legend, grid])):
        raise hmdtrack.Error(f"{out}: cannot write the image (is the extension .png?)")
    return out

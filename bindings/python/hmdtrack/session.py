# SPDX-License-Identifier: Apache-2.0
"""The running statistics a session-normalized encoder's graph takes with every frame (docs/model-package.md,
"Session normalization"), kept in numpy for Python code that runs the graph itself — the bench's Python
peer, the int8 calibration. The C++ Encoder keeps its own (in double, as here)."""

from __future__ import annotations

import numpy as np

from . import ROLES


class SessionStatistics:
    """One session's running means of each role's transformed image and of its square, and their number n;
    with a session reference (the manifest's `session.reference`) the referenced roles' reference, the mean
    transformed image of the current neutral hold's frames. `session`: the manifest's `session` block;
    `shapes`: role -> the image tensor's shape [1, 1, H, W]."""

    def __init__(self, session: dict, shapes: dict[str, tuple[int, ...]]):
        self.names = session
        self.n = 0
        self.mean = {r: np.zeros(shapes[r], np.float64) for r in ROLES}
        self.square = {r: np.zeros(shapes[r], np.float64) for r in ROLES}
        referenced = (session.get("reference") or {}).get("inputs", {})
        self.reference = {r: np.zeros(shapes[r], np.float64) for r in referenced}
        self.held = 0  # frames in the reference
        self.holding = False

    @property
    def outputs(self) -> list[str]:
        """The graph outputs to ask for and give back to `add`: each role's transformed image."""
        return [self.names["inputs"][r]["transformed"] for r in ROLES]

    def feed(self) -> dict[str, np.ndarray]:
        """The graph inputs of the statistics for the session's next frame."""
        out = {self.names["frames"]: np.array([self.n], np.float32)}
        for r in ROLES:
            out[self.names["inputs"][r]["mean"]] = self.mean[r].astype(np.float32)
            out[self.names["inputs"][r]["square"]] = self.square[r].astype(np.float32)
        if self.reference:
            names = self.names["reference"]
            for r in self.reference:
                out[names["inputs"][r]] = self.reference[r].astype(np.float32)
            out[names["weight"]] = np.array([1.0 if self.held else 0.0], np.float32)
        return out

    def add(self, transformed: list[np.ndarray], neutral: bool = False) -> None:
        """Adds the frame the graph just ran on (its `outputs`, in that order), with the weight the graph gave
        it: m = (n·mean + h) / (n + 1), and likewise for h²; a frame run during a neutral hold (`neutral`) to
        the reference as well, a hold that starts anew replacing it."""
        n = self.n
        for r, h in zip(ROLES, transformed):
            h = h.astype(np.float64)
            self.mean[r] = (n * self.mean[r] + h) / (n + 1)
            self.square[r] = (n * self.square[r] + h * h) / (n + 1)
            if neutral and r in self.reference:
                k = self.held if self.holding else 0
                self.reference[r] = (k * self.reference[r] + h) / (k + 1)
        if neutral:
            self.held = (self.held if self.holding else 0) + 1
        self.holding = neutral
        self.n = n + 1

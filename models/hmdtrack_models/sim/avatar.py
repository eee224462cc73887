# SPDX-License-Identifier: Apache-2.0
"""A stand-in for the rendering encoder's code z_t: a fixed, seeded, smooth nonlinear map s_t → R^256.

The map is one and the same for every recording and both domains (it belongs to "the avatar"); what
§5.1 needs of it is that z is a smooth function of the facial state, known for synthetic frames.
"""

from __future__ import annotations

import numpy as np

from .expression import NAMES, PARAMETERS

Z_DIM = 256
HIDDEN = 64
AVATAR_SEED = 20180812


class AvatarCode:
    def __init__(self, seed: int = AVATAR_SEED, z_dim: int = Z_DIM):
        rng = np.random.default_rng(seed)
        p = len(NAMES)
        self.low = np.array([PARAMETERS[n][0] for n in NAMES])
        self.high = np.array([PARAMETERS[n][1] for n in NAMES])
        self.W1 = rng.normal(0, 1.5 / np.sqrt(p), (HIDDEN, p))
        self.b1 = rng.normal(0, 0.3, HIDDEN)
        self.W2 = rng.normal(0, 1.0 / np.sqrt(HIDDEN), (z_dim, HIDDEN))
        self.W0 = rng.normal(0, 0.5 / np.sqrt(p), (z_dim, p))

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """z for s [..., P] → [..., 256], float64."""
        x = 2.0 * (s - self.low) / (self.high - self.low) - 1.0
        return np.tanh(x @ self.W1.T + self.b1) @ self.W2.T + x @ self.W0.T

# SPDX-License-Identifier: Apache-2.0
"""Identity parameters: face shape, skin albedo texture, iris size and colour, drawn from a seed."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class Identity:
    index: int
    ipd: float                 # m, distance between eyeball centres
    eye_radius: float          # m
    face_width: float          # m, radius of curvature of the face across
    face_height: float         # m, radius of curvature up-down
    face_front: float          # m, z of the face surface at the nose bridge line
    mouth_y: float             # m, height of the mouth centre below the eyes
    mouth_width: float         # m, half-width of the mouth at rest
    lip_thickness: float       # m
    socket_depth: float        # m
    brow_height: float         # m, above the eye centre
    iris_radius: float         # m
    pupil_radius: float        # m
    skin_rgb: tuple[float, float, float]
    lip_rgb: tuple[float, float, float]
    iris_rgb: tuple[float, float, float]
    brow_rgb: tuple[float, float, float]
    skin_ir: float             # IR albedo of skin (~850 nm: high, little contrast between people)
    iris_ir: float
    texture_seed: int = field(repr=False)

    def as_metadata(self) -> dict[str, str]:
        return {f"identity.{k}": (f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in asdict(self).items()}


def draw_identity(index: int) -> Identity:
    """Identity number `index`: the same numbers for the same index, in any recording."""
    rng = np.random.default_rng([2018, 5, 1, index])  # a stream of its own, apart from expression seeds
    tone = rng.uniform(0.25, 0.85)  # melanin: dark to light
    skin = (0.35 + 0.55 * tone, 0.22 + 0.45 * tone, 0.16 + 0.38 * tone)
    iris_kind = rng.random()
    iris = (0.25, 0.35, 0.55) if iris_kind < 0.3 else (0.35, 0.4, 0.2) if iris_kind < 0.45 else (0.3, 0.18, 0.08)
    return Identity(
        index=index,
        ipd=rng.uniform(0.058, 0.070),
        eye_radius=rng.uniform(0.0115, 0.0125),
        face_width=rng.uniform(0.06, 0.08),
        face_height=rng.uniform(0.10, 0.14),
        face_front=rng.uniform(0.020, 0.026),
        mouth_y=-rng.uniform(0.064, 0.074),
        mouth_width=rng.uniform(0.022, 0.028),
        lip_thickness=rng.uniform(0.006, 0.010),
        socket_depth=rng.uniform(0.002, 0.004),
        brow_height=rng.uniform(0.016, 0.021),
        iris_radius=rng.uniform(0.0056, 0.0062),
        pupil_radius=rng.uniform(0.0016, 0.0026),
        skin_rgb=skin,
        lip_rgb=(min(1.0, skin[0] * 0.95), skin[1] * 0.6, skin[2] * 0.65),
        iris_rgb=iris,
        brow_rgb=(0.12 + 0.2 * tone, 0.09 + 0.15 * tone, 0.06 + 0.1 * tone),
        skin_ir=rng.uniform(0.55, 0.7),
        iris_ir=rng.uniform(0.35, 0.5),
        texture_seed=int(rng.integers(1 << 31)),
    )


def gray(rgb: tuple[float, float, float]) -> float:
    """ITU-R BT.601 luma, as OpenCV's RGB→gray conversion."""
    return 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]

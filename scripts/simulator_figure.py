# SPDX-License-Identifier: Apache-2.0
"""docs/figures/simulator-frames.png: the same expressions seen by the three headset cameras in both
domains, side by side.

    .venv/bin/python scripts/simulator_figure.py [--out docs/figures/simulator-frames.png]
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from hmdtrack_models.sim import cameras, expression, identity, render

TILE = 200


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="docs/figures/simulator-frames.png")
    args = p.parse_args()
    idt = identity.draw_identity(0)
    cams = cameras.apply_slip(cameras.headset_cameras(TILE, TILE, idt.ipd),
                              cameras.draw_slip(np.random.default_rng(0), 2.0, 1.0))
    neutral = np.zeros(len(expression.NAMES))
    talk = neutral.copy()
    for name, v in (("jaw_open", 0.7), ("lip_stretch", 0.4), ("gaze_yaw", 0.5), ("gaze_pitch", 0.2),
                    ("smile_left", 0.6), ("smile_right", 0.5), ("squint", 0.3)):
        talk[expression.INDEX[name]] = v
    tongue = neutral.copy()
    for name, v in (("jaw_open", 0.5), ("tongue_out", 0.9), ("gaze_yaw", -0.6), ("gaze_pitch", -0.3),
                    ("blink_right", 0.7), ("brow_raise", 1.0)):
        tongue[expression.INDEX[name]] = v
    rows = []
    for label, s in (("talking, smiling, looking left-up", talk), ("tongue out, right eye closing", tongue)):
        for domain in ("real", "synthetic"):
            tiles = []
            for role, side in (("mouth", None), ("eye_left", 1.0), ("eye_right", -1.0)):
                r = render.CameraRenderer(cams[role], idt, domain, side)
                img, _ = r.render(s, np.random.default_rng(1))
                tile = np.clip(img + 0.5, 0, 255).astype(np.uint8)
                cv2.putText(tile, f"{domain} {role}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 255, 1, cv2.LINE_AA)
                tiles.append(tile)
            rows.append(np.hstack(tiles))
        cv2.putText(rows[-2], label, (4, TILE - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 255, 1, cv2.LINE_AA)
    cv2.imwrite(args.out, np.vstack(rows), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

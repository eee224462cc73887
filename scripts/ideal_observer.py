#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""How well one facial parameter can be read from a real-domain headset frame at all, by an observer that
knows everything else: the person, the headset's slip, the exposure, the other fourteen parameters and the
simulator.

For frames of a simulated session (the same identity, seed, length and rate give the same face, slip and
expressions as `hmdtrack simulate`), each camera that sees the parameter renders templates with it moved
over a grid and everything else exact. A noisy frame is drawn as the recording draws it (the renderer's
sensor noise, then 8-bit quantization), both are reduced to the encoder's input side by k×k block means
(the SDK's area resize), and the observer takes the grid value of least squared error, each pixel
weighted by its noise variance: the maximum-likelihood estimate under the simulator's Gaussian noise
model. Its error over the frames, against the parameter's variance in the recording, gives r2.

This is an achievable reading, not a bound: a real encoder knows less (not the person, not the other
parameters), so what it cannot reach here no encoder can; what it reaches here says the frames carry the
parameter at that resolution, and that an encoder missing it is short of learning, not of pixels
(models/README.md, session 16). A Cramér-Rao bound is not used: the renderer samples each pixel at its
centre and quantizes the face's geometry (sim/render.py), so frames are not differentiable in the
parameters: on single frames this estimator's spread came out between 0.06 and 4 times such a bound's.

  .venv/bin/python scripts/ideal_observer.py --identity 9 --seed 3000 --parameter vergence gaze_yaw \
      --pool 1 2 4 --every 30 --json
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from hmdtrack_models.sim.cameras import apply_slip, headset_cameras
from hmdtrack_models.sim.expression import INDEX, NAMES, PARAMETERS
from hmdtrack_models.sim.identity import draw_identity
from hmdtrack_models.sim.render import CameraRenderer
from hmdtrack_models.sim.session import ROLES, SessionConfig, headset_renderers, session_slip, session_states

SHOT, READ, QUANTIZATION = 0.6, 2.5, 1.0 / 12.0  # the real sensor (sim/render.py): DN² per DN, DN, DN²


def session(identity: int, seed: int, frames: int, fps: float, size: int) -> SessionConfig:
    """The real-domain session `hmdtrack simulate` records for these arguments. Real only: the noise model
    above is the real sensor's (the synthetic one also blurs the image before its noise)."""
    return SessionConfig(out=None, domain="real", identity=identity, seed=seed, frames=frames, fps=fps,
                         width=size, height=size)


def renderers(config: SessionConfig) -> dict[str, CameraRenderer]:
    """The session's headset renderers, slip included, as `hmdtrack simulate` builds them."""
    idt = draw_identity(config.identity)
    cameras = apply_slip(headset_cameras(config.width, config.height, idt.ipd), session_slip(config))
    return dict(zip(ROLES, headset_renderers(config, cameras, idt)))


def block_mean(a: np.ndarray, k: int) -> np.ndarray:
    h, w = (a.shape[-2] // k) * k, (a.shape[-1] // k) * k
    a = a[..., :h, :w]
    return a.reshape(*a.shape[:-2], h // k, k, w // k, k).mean(axis=(-3, -1))


def seen_by(renderer: CameraRenderer, s: np.ndarray, parameter: int) -> bool:
    """Whether moving the parameter across its whole range changes this camera's image of frame s."""
    low, high = PARAMETERS[NAMES[parameter]]
    a, b = s.copy(), s.copy()
    a[parameter], b[parameter] = low, high
    return bool(np.any(renderer._render_linear(a)[0] != renderer._render_linear(b)[0]))


def estimate(cams: list[CameraRenderer], s: np.ndarray, parameter: int, grid: np.ndarray, pool: int,
             rng: np.random.Generator, fallback: float, noise: bool = True) -> float:
    """The observer's reading of s[parameter] from one noisy frame of `cams` (the rest of s known);
    `fallback` where no camera sees the parameter in this frame (the tongue behind closed lips)."""
    cost = np.zeros(len(grid))
    for renderer in cams:
        if not seen_by(renderer, s, parameter):
            continue
        clean = renderer._render_linear(s)[0].astype(np.float32)
        frame = renderer._sensor(clean.copy(), rng, 1.0) if noise else clean.copy()
        frame = np.floor(np.clip(frame + 0.5, 0, 255))  # as the recording stores it (sim/session.py)
        templates = []
        for g in grid:
            t = s.copy()
            t[parameter] = g
            templates.append(np.clip(renderer._render_linear(t)[0], 0, 255))
        T = block_mean(np.stack(templates).astype(np.float64), pool)
        variance = (SHOT * block_mean(np.clip(clean, 0, 255), pool) + READ ** 2 + QUANTIZATION) / pool ** 2
        cost += (((block_mean(frame, pool)[None] - T) ** 2) / variance[None]).sum(axis=(1, 2))
    if np.ptp(cost) == 0:
        return fallback
    i = int(np.clip(np.argmin(cost), 1, len(grid) - 2))
    # The parabola through the least cost and its neighbours: a reading finer than the grid.
    a, b, c = cost[i - 1], cost[i], cost[i + 1]
    curvature = a - 2 * b + c
    offset = float(np.clip(0.5 * (a - c) / curvature, -1, 1)) if curvature > 0 else 0.0
    step = grid[i + 1] - grid[i] if offset > 0 else grid[i] - grid[i - 1]
    return float(grid[i] + offset * step)


def read(renderers: dict, states: np.ndarray, name: str, pools: list[int], frames: np.ndarray, seed: int,
         grid_points: int = 101) -> dict:
    """r2 and RMS error of the observer's readings of `name` over `frames`, per pooling."""
    k = INDEX[name]
    low, high = PARAMETERS[name]
    spread = float(states[:, k].std())
    if spread < 1e-9:
        return {"moving": False}
    cams = list(renderers.values())
    out = {"moving": True, "std_in_recording": round(spread, 5)}
    step = 6 * spread / (grid_points - 1)
    for pool in pools:
        errors = []
        for t in frames:
            # A grid of ±3 standard deviations of the recording about the truth, moved by a random part of
            # a step so that the truth is no grid point, inside the parameter's range.
            rng = np.random.default_rng([seed, 11, int(t), pool])
            centre = states[t, k] + rng.uniform(-0.5, 0.5) * step
            grid = np.unique(np.clip(centre + 3 * spread * np.linspace(-1, 1, grid_points), low, high))
            errors.append(estimate(cams, states[t], k, grid, pool, rng, float(states[:, k].mean())) - states[t, k])
        rms = float(np.sqrt(np.mean(np.square(errors))))
        side = renderers[ROLES[0]].camera.width // pool
        out[f"{side}px"] = {"rms_error": round(rms, 5), "r2": round(1.0 - rms ** 2 / spread ** 2, 4),
                            "grid_step": round(step, 5)}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--identity", type=int, required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--fps", type=float, default=15.0)
    parser.add_argument("--size", type=int, default=128, help="the recording's side in pixels")
    parser.add_argument("--parameter", nargs="+", default=list(NAMES), choices=list(NAMES))
    parser.add_argument("--pool", type=int, nargs="+", default=[1, 2], help="k×k block means: input side = size / k")
    parser.add_argument("--every", type=int, default=30, help="read every N-th frame")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.every < 1 or any(k < 1 or args.size // k < 8 for k in args.pool):
        parser.error("--every must be at least 1, and --pool leave an input of 8 pixels or more")

    config = session(args.identity, args.seed, args.frames, args.fps, args.size)
    states = session_states(config)
    cams = renderers(config)
    frames = np.arange(0, len(states), args.every)
    result = {"identity": args.identity, "seed": args.seed, "size": args.size, "domain": "real",
              "frames_read": len(frames),
              "parameters": {n: read(cams, states, n, args.pool, frames, args.seed) for n in args.parameter}}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for name, r in result["parameters"].items():
            readings = [f"{side} r2 {v['r2']:.3f} (rms {v['rms_error']:.4f})" for side, v in r.items()
                        if isinstance(v, dict)]
            print(f"{name}: " + ("; ".join(readings) if r["moving"] else "does not move in this recording"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

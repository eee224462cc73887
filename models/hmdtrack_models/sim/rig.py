# SPDX-License-Identifier: Apache-2.0
"""The multi-camera capture rig, head and board motion, and ChArUco board views (calibration sessions).

Frames: the rig frame is where the head sits at rest (same axes as the head frame: x to the subject's
left, y up, z out of the face); T_rig_head(t) is the head's pose in it. A ChArUco board's frame is
OpenCV's: origin at the board's top-left corner, x along its rows, y down its columns, z into the board.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .cameras import Camera, look_at, rotation
from .expression import smooth_noise

RIG_DISTANCE = 1.0          # m from the head
RIG_FOCAL = 5.5             # focal length in units of the image width (a ~10° lens: the face fills it)
RIG_DISTORTION = (-0.04, 0.01, 0.0, 0.0)
HEAD_CENTRE = np.array([0.0, -0.03, 0.0])  # what the rig cameras look at (head frame)


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board (OpenCV's layout), sized for the headset cameras' few-centimetre range."""
    squares_x: int = 9
    squares_y: int = 7
    square_m: float = 0.007
    marker_m: float = 0.00525
    dictionary: str = "DICT_4X4_50"

    def board(self):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, d)

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def as_metadata(self) -> dict[str, str]:
        return {"board.type": "charuco", "board.dictionary": self.dictionary,
                "board.squares": f"{self.squares_x}x{self.squares_y}", "board.square_m": f"{self.square_m:g}",
                "board.marker_m": f"{self.marker_m:g}"}


def rig_cameras(n: int, width: int, height: int) -> dict[str, Camera]:
    """N cameras spread over the frontal hemisphere (azimuth ±60°, elevation −25°..35°) at ~1 m, all
    looking at the head. Their `T_head_cam` field holds T_rig_cam."""
    if not 1 <= n <= 40:
        raise ValueError(f"--rig must be within 1..40 cameras, got {n}")
    cams = {}
    golden = np.pi * (3 - np.sqrt(5))
    for i in range(n):
        # A golden-angle spiral over the cap gives even coverage for any n.
        f = (i + 0.5) / n
        azimuth = np.deg2rad(60) * np.sqrt(f) * np.cos(i * golden)
        elevation = np.deg2rad(5) + np.deg2rad(30) * np.sqrt(f) * np.sin(i * golden)
        distance = RIG_DISTANCE * (1 + 0.05 * np.cos(3.0 * i))
        pos = HEAD_CENTRE + distance * np.array([np.sin(azimuth) * np.cos(elevation), np.sin(elevation),
                                                 np.cos(azimuth) * np.cos(elevation)])
        fpx = RIG_FOCAL * width
        K = np.array([[fpx, 0, (width - 1) / 2], [0, fpx, (height - 1) / 2], [0, 0, 1]])
        name = f"rig{i:02d}"
        cams[name] = Camera(name, width, height, K, np.array(RIG_DISTORTION), look_at(pos, HEAD_CENTRE))
    return cams


def _smooth_pose(rng, frames, fps, rot_deg, trans_m, timescale_s) -> np.ndarray:
    """Smooth random rigid motions around identity: [frames, 4, 4]."""
    r = np.stack([smooth_noise(rng, frames, fps, timescale_s) for _ in range(3)], axis=1)
    t = np.stack([smooth_noise(rng, frames, fps, timescale_s) for _ in range(3)], axis=1)
    T = np.tile(np.eye(4), (frames, 1, 1))
    for i in range(frames):
        T[i, :3, :3] = rotation(np.deg2rad(rot_deg) * np.clip(r[i], -2, 2) / 2)
        T[i, :3, 3] = trans_m * np.clip(t[i], -2, 2) / 2
    return T


def head_poses(rng, frames, fps, moving: bool) -> np.ndarray:
    """T_rig_head per frame: a head that moves (±8°, ±2 cm) in calibration sessions, one that stays at
    a per-session pose near rest otherwise (so image-based rendering from the rig can be checked)."""
    if moving:
        return _smooth_pose(rng, frames, fps, 8.0, 0.02, 1.5)
    still = _smooth_pose(rng, 1, fps, 4.0, 0.01, 1.0)[0]
    return np.tile(still, (frames, 1, 1))


# Where the board is held in front of each headset camera (distance along its optical axis, m): at the
# eye cameras' short working distance a few squares fill the view, at the mouth camera's the whole board.
BOARD_DISTANCE = {"mouth": (0.030, 0.004), "eye_left": (0.024, 0.003), "eye_right": (0.024, 0.003)}
BOARD_DWELL_S = 1.0  # time in front of one camera before moving on to the next


def board_poses(rng, frames, fps, spec: BoardSpec, cameras: dict[str, Camera]) -> np.ndarray:
    """T_head_board per frame: the board is held in front of each headset camera in turn (mouth,
    eye_left, eye_right, BOARD_DWELL_S each, or a third of a shorter session), facing it from its
    working distance, drifting sideways and in depth and tilting up to ±30°, while the rig sees its
    printed side from the front. Each headset camera thus sees it from many directions, and at every
    instant the rig sees it too."""
    w, h = spec.size_m
    roles = list(cameras)
    t = np.arange(frames) / fps
    # A short session still visits every camera: it dwells a third of its length at each.
    dwell = min(BOARD_DWELL_S, frames / fps / len(roles))
    which = (np.floor(t / dwell + rng.uniform(0, len(roles))).astype(int)) % len(roles)
    drift = np.stack([np.clip(smooth_noise(rng, frames, fps, 0.5), -2, 2) / 2 for _ in range(3)], axis=1)
    tilt = _smooth_pose(rng, frames, fps, 30.0, 0.0, 0.4)
    spin = np.deg2rad(20) * np.clip(smooth_noise(rng, frames, fps, 0.8), -2, 2) / 2
    out = np.tile(np.eye(4), (frames, 1, 1))
    for i in range(frames):
        role = roles[which[i]]
        cam = cameras[role]
        mean, spread = BOARD_DISTANCE.get(role, (0.04, 0.006))
        d = mean + spread * drift[i, 2]
        R_cam, p_cam = cam.T_head_cam[:3, :3], cam.T_head_cam[:3, 3]
        # Sideways within a quarter of the view's width at that distance.
        lateral = 0.25 * d * cam.width / (2 * cam.K[0, 0]) * drift[i, :2]
        centre = p_cam + R_cam @ np.array([lateral[0], lateral[1], d])
        # Board axes ≈ the camera's (z into the board = away from the camera), tilted and spun.
        R = R_cam @ tilt[i, :3, :3] @ rotation([0.0, 0.0, spin[i]])
        out[i, :3, :3] = R
        out[i, :3, 3] = centre - R @ np.array([w / 2, h / 2, 0.0])  # origin at the top-left corner
    return out


class BoardRenderer:
    """Views of a ChArUco board through one camera: ray-plane intersection, the board's texture sampled
    from a mip level matched to the pixel footprint, shading, lens blur, sensor noise."""

    TEXELS_PER_M = 20_000  # 0.05 mm texels at level 0

    def __init__(self, camera: Camera, spec: BoardSpec, ir: bool):
        self.camera, self.spec, self.ir = camera, spec, ir
        w, h = spec.size_m
        size = (int(round(w * self.TEXELS_PER_M)), int(round(h * self.TEXELS_PER_M)))
        texture = spec.board().generateImage(size, marginSize=0, borderBits=1).astype(np.float32) / 255.0
        self.levels = [texture]
        while min(self.levels[-1].shape) > 64:
            self.levels.append(cv2.pyrDown(self.levels[-1]))
        origin, d = camera.rays()
        self.o_cam, self.d_cam = origin, d  # in the camera's reference frame (head or rig)
        self.focal = float(camera.K[0, 0])

    def render(self, T_ref_board: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        R, t = T_ref_board[:3, :3], T_ref_board[:3, 3]
        o = R.T @ (self.o_cam - t)
        d = self.d_cam @ R  # = (R^T d) per ray
        dz = d[..., 2]
        lam = np.where(np.abs(dz) > 1e-9, -o[2] / np.where(np.abs(dz) > 1e-9, dz, 1.0), -1.0)
        x = o[0] + lam * d[..., 0]
        y = o[1] + lam * d[..., 1]
        w, h = self.spec.size_m
        on_board = (lam > 0) & (x >= 0) & (y >= 0) & (x <= w) & (y <= h)
        # Mip level: texels per pixel at the board's distance.
        distance = np.median(lam[on_board]) if on_board.any() else 1.0
        footprint = distance / self.focal * self.TEXELS_PER_M
        level = int(np.clip(np.floor(np.log2(max(footprint, 1.0))), 0, len(self.levels) - 1))
        tex = self.levels[level]
        # Pixel centres: texel i of level 0 is centred at (i + 0.5) / TEXELS_PER_M, and pyrDown keeps
        # every other texel, so level L's pixel j sits at level-0 texel 2^L j: u_L = (u_0 - 0.5) / 2^L.
        u = ((x * self.TEXELS_PER_M - 0.5) / 2 ** level).astype(np.float32)
        v = ((y * self.TEXELS_PER_M - 0.5) / 2 ** level).astype(np.float32)
        albedo = cv2.remap(tex, u, v,
                           cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        albedo = 0.05 + 0.85 * albedo  # matte print: black ink is not black
        cos = np.abs(dz)
        if self.ir:
            # Lit by the headset's own LEDs: inverse-square falloff from the camera, exposed (like a
            # settled auto-exposure) for the board's median distance.
            shade = 0.25 + 0.75 * cos
            light = np.clip((distance / np.maximum(lam, 1e-3)) ** 2, 0, 2.0)
            image = np.where(on_board, 200 * albedo * shade * light, 6.0)
        else:
            image = np.where(on_board, 220 * albedo * (0.35 + 0.65 * cos), 4.0)
        image = cv2.GaussianBlur(image.astype(np.float32), (0, 0), 0.7)
        noise = rng.standard_normal(image.shape, dtype=np.float32)
        read_noise = 2.0 if self.ir else 0.6  # machine-vision rig cameras at low gain are quieter than headset sensors
        image += noise * np.sqrt(np.maximum(image, 0) * 0.3 + read_noise ** 2)
        return image

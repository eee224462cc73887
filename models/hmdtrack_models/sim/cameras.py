# SPDX-License-Identifier: Apache-2.0
"""Camera models (pinhole + radial-tangential distortion, OpenCV's), the headset layout and its slip.

Frames: the head frame has x towards the subject's left, y up, z out of the face, origin midway
between the eyeball centres. Camera frames are OpenCV's (x right, y down, z along the optical axis).
T_A_B maps points from frame B to frame A (4x4, metres).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# Radial-tangential distortion of a wide-angle headset lens (k1, k2, p1, p2), in normalized coordinates.
HEADSET_DISTORTION = (-0.22, 0.06, 4e-4, -3e-4)


@dataclass
class Camera:
    name: str
    width: int
    height: int
    K: np.ndarray            # 3x3
    dist: np.ndarray         # k1, k2, p1, p2
    T_head_cam: np.ndarray   # 4x4, the camera's true pose on the head (slip included)

    @property
    def intrinsics(self) -> list[float]:
        return [float(self.K[0, 0]), float(self.K[1, 1]), float(self.K[0, 2]), float(self.K[1, 2])]

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Origin (3,) and unit directions (H, W, 3) in the head frame, one per pixel centre."""
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        pix = np.stack([u.ravel(), v.ravel()], axis=1)[:, None, :]
        norm = cv2.undistortPointsIter(pix, self.K, self.dist, None, None,
                                       (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10))[:, 0, :]
        d_cam = np.concatenate([norm, np.ones((len(norm), 1))], axis=1)
        d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
        R, t = self.T_head_cam[:3, :3], self.T_head_cam[:3, 3]
        d = (d_cam @ R.T).reshape(self.height, self.width, 3)
        return t.copy(), d

    def project(self, points_head: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of head-frame points (N, 3), distortion included."""
        T_cam_head = np.linalg.inv(self.T_head_cam)
        rvec, _ = cv2.Rodrigues(T_cam_head[:3, :3])
        px, _ = cv2.projectPoints(np.asarray(points_head, np.float64).reshape(-1, 1, 3), rvec, T_cam_head[:3, 3],
                                  self.K, self.dist)
        return px.reshape(-1, 2)


def look_at(position, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """T_head_cam of a camera at `position` whose optical axis goes through `target`, image 'up' along `up`."""
    p, q, up = np.asarray(position, float), np.asarray(target, float), np.asarray(up, float)
    z = q - p
    z /= np.linalg.norm(z)
    y = -up - np.dot(-up, z) * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, p
    return T


def rotation(axis_angle) -> np.ndarray:
    R, _ = cv2.Rodrigues(np.asarray(axis_angle, np.float64).reshape(3, 1))
    return R


def headset_cameras(width: int, height: int, ipd: float = 0.064) -> dict[str, Camera]:
    """The nominal headset: one camera below each eye looking up at it, one below the nose looking at
    the mouth (roughly where a Quest Pro or Vive Focus 3 face tracker puts them)."""
    ex = ipd / 2
    layout = {
        "mouth": ((0.0, -0.100, 0.058), (0.0, -0.072, 0.016), 0.5),
        "eye_left": ((ex, -0.022, 0.032), (ex, 0.0, 0.006), 0.52),
        "eye_right": ((-ex, -0.022, 0.032), (-ex, 0.0, 0.006), 0.52),
    }
    cams = {}
    for role, (pos, target, f_rel) in layout.items():
        f = f_rel * width
        K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
        cams[role] = Camera(role, width, height, K, np.array(HEADSET_DISTORTION), look_at(pos, target))
    return cams


def draw_slip(rng: np.random.Generator, max_mm: float, max_deg: float) -> np.ndarray:
    """A rigid offset of the headset on the head, uniform in a ball of max_mm and max_deg: T_head_headset."""
    def in_ball(radius):
        v = rng.normal(size=3)
        return v / np.linalg.norm(v) * radius * rng.random() ** (1 / 3)

    T = np.eye(4)
    T[:3, :3] = rotation(in_ball(np.deg2rad(max_deg)))
    T[:3, 3] = in_ball(max_mm * 1e-3)
    return T


def apply_slip(cams: dict[str, Camera], T_slip: np.ndarray) -> dict[str, Camera]:
    """The same cameras on a headset that sits T_slip off its nominal place. The slip rotates about the
    headset's own centre (between the eye cameras), not about the head origin."""
    centre = np.mean([c.T_head_cam[:3, 3] for c in cams.values()], axis=0)
    C, Ci = np.eye(4), np.eye(4)
    C[:3, 3], Ci[:3, 3] = centre, -centre
    T = C @ T_slip @ Ci
    return {k: Camera(c.name, c.width, c.height, c.K, c.dist, T @ c.T_head_cam) for k, c in cams.items()}

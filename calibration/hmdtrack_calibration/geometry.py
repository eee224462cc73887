# SPDX-License-Identifier: Apache-2.0
"""Rigid transforms and projection. T_A_B is 4x4 and maps points from frame B to frame A (metres);
camera frames are OpenCV's (x right, y down, z along the optical axis)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, np.asarray(t).ravel()
    return T


def inv(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def exp_so3(w: np.ndarray) -> np.ndarray:
    R, _ = cv2.Rodrigues(np.asarray(w, np.float64).reshape(3, 1))
    return R


def log_so3(R: np.ndarray) -> np.ndarray:
    w, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    return w.ravel()


def from_rvec_tvec(rvec, tvec) -> np.ndarray:
    return make_T(exp_so3(rvec), tvec)


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """The angle of the rotation R_a R_bᵀ."""
    c = (np.trace(R_a @ R_b.T) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def mean_rotation(Rs: np.ndarray) -> np.ndarray:
    """The chordal L2 mean of rotations (the SO(3) projection of their arithmetic mean)."""
    U, _, Vt = np.linalg.svd(np.sum(Rs, axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def robust_mean_pose(Ts: np.ndarray, iterations: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A pose that many noisy estimates agree on, and which estimates agree (inliers).

    Rotation: chordal mean; translation: median; then estimates further than 5 robust standard
    deviations (1.4826 · MAD) from it, and further than 0.5° or 0.5 mm, are dropped and it is
    recomputed. The floors keep views that are merely noisier (fewer corners, a steeper board) for
    the bundle adjustment, which weighs every corner alike; what is dropped here is a gross error (a
    frame paired with the wrong instant, a board pose flipped by PnP's planar ambiguity).
    """
    keep = np.ones(len(Ts), bool)
    mean = Ts[0]
    for _ in range(iterations):
        R = mean_rotation(Ts[keep, :3, :3])
        t = np.median(Ts[keep, :3, 3], axis=0)
        mean = make_T(R, t)
        ang = np.array([rotation_angle_deg(T[:3, :3], R) for T in Ts])
        dist = np.linalg.norm(Ts[:, :3, 3] - t, axis=1)
        lim_a = max(5 * 1.4826 * np.median(ang[keep]), 0.5)
        lim_t = max(5 * 1.4826 * np.median(dist[keep]), 5e-4)
        new = (ang <= lim_a) & (dist <= lim_t)
        if new.sum() < max(1, len(Ts) // 2) or np.array_equal(new, keep):
            break
        keep = new
    return mean, keep


@dataclass
class CameraModel:
    """Pinhole + radial-tangential distortion (OpenCV's k1, k2, p1, p2[, k3])."""

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray

    @classmethod
    def from_intrinsics(cls, width, height, intrinsics, dist) -> CameraModel:
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        return cls(int(width), int(height), np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]),
                   np.asarray(dist, np.float64).ravel())

    @property
    def intrinsics(self) -> list[float]:
        return [float(self.K[0, 0]), float(self.K[1, 1]), float(self.K[0, 2]), float(self.K[1, 2])]

    def project(self, T_cam_X: np.ndarray, points_X: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of points (N, 3) given in frame X."""
        rvec = log_so3(T_cam_X[:3, :3])
        px, _ = cv2.projectPoints(np.asarray(points_X, np.float64).reshape(-1, 1, 3), rvec, T_cam_X[:3, 3],
                                  self.K, self.dist)
        return px.reshape(-1, 2)

    def in_front(self, T_cam_X: np.ndarray, points_X: np.ndarray) -> np.ndarray:
        return (np.asarray(points_X) @ T_cam_X[:3, :3].T + T_cam_X[:3, 3])[:, 2] > 1e-6

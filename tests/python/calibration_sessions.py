# SPDX-License-Identifier: Apache-2.0
"""Calibration sessions at the level of corner observations: the simulator's rig, headset cameras (with
slip), head and board motion, and each camera's view of the board's corners with Gaussian pixel
noise of a chosen σ. Known truth, exact noise model, no image rendering: what the accuracy and
Monte-Carlo tests of the calibration tool need."""

from __future__ import annotations

import numpy as np
from hmdtrack_calibration.boards import Board, Detection
from hmdtrack_calibration.geometry import CameraModel, inv
from hmdtrack_calibration.rigfile import RigCamera
from hmdtrack_calibration.session import Session
from hmdtrack_models.sim.cameras import apply_slip, draw_slip, headset_cameras
from hmdtrack_models.sim.rig import BoardSpec, board_poses, head_poses, rig_cameras

BOARD = Board("charuco", 9, 7, 0.007, 0.00525, "DICT_4X4_50")


def model_of(cam) -> CameraModel:
    return CameraModel(cam.width, cam.height, cam.K.copy(), np.asarray(cam.dist, float).copy())


def observe(model: CameraModel, T_cam_board: np.ndarray, noise_px: float, rng) -> Detection:
    """The board corners a camera sees: in front of it, facing it, inside the image (2 px margin)."""
    pts = BOARD.corners
    p_cam = pts @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    facing = T_cam_board[:3, 2] @ (T_cam_board[:3, 3] / np.linalg.norm(T_cam_board[:3, 3])) > 0.2
    ids = np.nonzero(p_cam[:, 2] > 0.005)[0]
    if not facing or len(ids) == 0:
        return Detection(np.zeros(0, int), np.zeros((0, 2)))
    px = model.project(T_cam_board, pts[ids])
    inside = (px[:, 0] > 2) & (px[:, 1] > 2) & (px[:, 0] < model.width - 3) & (px[:, 1] < model.height - 3)
    ids, px = ids[inside], px[inside]
    return Detection(ids, px + rng.normal(0, noise_px, px.shape))


def simulated_session(seed: int = 0, instants: int = 36, fps: float = 6.0, noise_px: float = 0.3,
                      noise_seed: int | None = None, rig: int = 4, headset_size: int = 200):
    """(Session, true T_head_cam per role, true T_rig_board per instant)."""
    nominal = headset_cameras(headset_size, headset_size)
    cams = apply_slip(nominal, draw_slip(np.random.default_rng([seed, 2]), 2.0, 1.0))
    rig_cams = rig_cameras(rig, 800, 600)
    T_rig_head = head_poses(np.random.default_rng([seed, 4]), instants, fps, moving=True)
    T_head_board = board_poses(np.random.default_rng([seed, 5]), instants, fps, BoardSpec(), cams)
    T_rig_board = T_rig_head @ T_head_board
    rng = np.random.default_rng([seed, 99, noise_seed if noise_seed is not None else 0])
    rig_models = {f"cam{3 + i}": RigCamera(f"cam{3 + i}", model_of(c), c.T_head_cam) for i, c in
                  enumerate(rig_cams.values())}
    headset = {r: model_of(c) for r, c in cams.items()}
    detections = {}
    for k in range(instants):
        for name, rc in rig_models.items():
            detections[(name, k)] = observe(rc.model, inv(rc.T_rig_cam) @ T_rig_board[k], noise_px, rng)
        for role, c in cams.items():
            detections[(role, k)] = observe(headset[role], inv(c.T_head_cam) @ T_head_board[k], noise_px, rng)
    frames = {n: list(range(instants)) for n in [*rig_models, *cams]}
    session = Session("simulated", BOARD, rig_models, headset, {r: c.T_head_cam for r, c in nominal.items()},
                      np.arange(instants, dtype=np.int64) * int(1e9 / fps), T_rig_head, frames,
                      {n: i for i, n in enumerate(frames)}, detections, "sim")
    return session, {r: c.T_head_cam for r, c in cams.items()}, T_rig_board

# SPDX-License-Identifier: Apache-2.0
"""Capture-rig and calibration sessions: the recorded ground truth agrees with what the images show."""

from __future__ import annotations

import cv2
import hmdtrack
import numpy as np
import pytest
from hmdtrack_models.sim.rig import BoardSpec
from hmdtrack_models.sim.session import ROLES, SessionConfig, simulate


def matrices(table_values):
    return table_values.reshape(-1, 4, 4)


def project(points_ref, T_ref_cam, cam):
    """Pixel coordinates of reference-frame points in a camera described by the recording's sensor.yaml."""
    T_cam_ref = np.linalg.inv(T_ref_cam)
    rvec, _ = cv2.Rodrigues(T_cam_ref[:3, :3])
    fx, fy, cx, cy = cam.intrinsics
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    px, _ = cv2.projectPoints(points_ref.reshape(-1, 1, 3), rvec, T_cam_ref[:3, 3], K, np.array(cam.distortion))
    return px.reshape(-1, 2)


@pytest.fixture(scope="module")
def calibration_session(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal") / "session"
    return simulate(SessionConfig(out=out, frames=8, fps=5, seed=3, rig=6, calibration_board=True, width=320,
                                  height=320, rig_width=800, rig_height=600, workers=1, progress=False))


def test_calibration_session_layout(calibration_session):
    r = hmdtrack.RecordingReader(str(calibration_session))
    roles = [c.role for c in r.cameras]
    assert roles == [*ROLES, *["rig"] * 6]
    assert sorted(r.info.groundtruth) == ["T_head_cam.yaml", "board_pose.csv", "head_pose.csv", "rig.yaml"]
    assert r.info.metadata["board.squares"] == "9x7" and r.info.metadata["session"] == "calibration"
    rig = r.read_transforms("rig")
    for c, cam in enumerate(r.cameras):
        if cam.role == "rig":
            np.testing.assert_allclose(np.array(rig[cam.name]), np.array(cam.T_BS))  # T_rig_cam both places
        assert r.frame_count(c) == 8
    _, _, heads = r.read_groundtruth("head_pose")
    T = matrices(heads)
    assert np.abs(T[:, 3] - [0, 0, 0, 1]).max() == 0
    assert np.linalg.norm(T[0, :3, 3] - T[-1, :3, 3]) > 1e-4  # the head moves in calibration sessions


def test_board_corners_project_where_the_images_show_them(calibration_session):
    """ChArUco corners detected by OpenCV in every camera lie where the ground truth poses and the
    recorded intrinsics put them: rig cameras via T_rig_cam, headset cameras via T_rig_head · T_head_cam."""
    r = hmdtrack.RecordingReader(str(calibration_session))
    spec = BoardSpec()
    board = spec.board()
    detector = cv2.aruco.CharucoDetector(board)
    corners_board = np.asarray(board.getChessboardCorners(), np.float64)
    _, _, boards = r.read_groundtruth("board_pose")
    _, _, heads = r.read_groundtruth("head_pose")
    T_rig_board, T_rig_head = matrices(boards), matrices(heads)
    T_head_cam = r.read_transforms("T_head_cam")
    rig = r.read_transforms("rig")
    errors = {"rig": [], "headset": []}
    for c, cam in enumerate(r.cameras):
        for i in range(r.frame_count(c)):
            img = r.read_image(c, i)
            found, ids, _, _ = detector.detectBoard(img)
            if ids is None or len(ids) < 4:
                continue
            # OpenCV 4.10's CharucoDetector reports corners +0.5 px off in x and y (its corners on an
            # exact synthetic board sit on the pixel boundary's far side); cornerSubPix from there finds
            # the saddle without bias (checked on an exact checkerboard: edges at i + 0.5 come out at i + 0.5).
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
            found = cv2.cornerSubPix(img, found.astype(np.float32), (3, 3), (-1, -1), criteria)
            if cam.role == "rig":
                T_rig_cam = np.array(rig[cam.name]).reshape(4, 4)
            else:
                T_rig_cam = T_rig_head[i] @ np.array(T_head_cam[cam.role]).reshape(4, 4)
            pts_rig = (T_rig_board[i] @ np.c_[corners_board[ids.ravel()], np.ones(len(ids))].T).T[:, :3]
            predicted = project(pts_rig, T_rig_cam, cam)
            kind = "rig" if cam.role == "rig" else "headset"
            errors[kind].extend(np.linalg.norm(predicted - found.reshape(-1, 2), axis=1))
    for kind, e in errors.items():
        assert len(e) > 50, kind  # the board is seen by both kinds of camera
        # Sub-pixel agreement: corner detection on rendered, blurred, noisy images.
        assert np.median(e) < 0.2 and np.percentile(e, 95) < 1.0, (kind, np.median(e), np.percentile(e, 95))


def test_face_session_with_rig_views(tmp_path):
    root = simulate(SessionConfig(out=tmp_path / "face", frames=2, seed=1, rig=3, width=64, height=64,
                                  rig_width=160, rig_height=120, workers=1, progress=False, clean=True))
    r = hmdtrack.RecordingReader(str(root))
    assert [c.role for c in r.cameras][3:] == ["rig"] * 3
    assert r.info.metadata["session"] == "face"
    _, _, heads = r.read_groundtruth("head_pose")
    T = matrices(heads)
    np.testing.assert_array_equal(T[0], T[1])  # a still head, so rig images can be re-rendered
    assert r.has_groundtruth("z.csv")
    for c in range(3, 6):
        img = r.read_image(c, 0)
        assert (img > 30).mean() > 0.1  # the face is in view of every rig camera
    # The headset cameras still see the face through the same pipeline.
    assert len(list(hmdtrack.Tracker(str(root), "models/default"))) == 2


def test_rig_flag_defaults_to_eight_cameras():
    from hmdtrack.cli import build_parser

    assert build_parser().parse_args(["simulate", "--out", "x", "--rig"]).rig == 8
    assert build_parser().parse_args(["simulate", "--out", "x", "--rig", "12"]).rig == 12
    assert build_parser().parse_args(["simulate", "--out", "x"]).rig == 0


def test_calibration_board_needs_a_rig(tmp_path):
    with pytest.raises(ValueError, match="needs capture-rig cameras"):
        SessionConfig(out=tmp_path / "x", calibration_board=True).validate()
    with pytest.raises(ValueError, match="1..40"):
        SessionConfig(out=tmp_path / "x", rig=41).validate()

#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Calibrate a headset's cameras against the capture rig: each camera's lens from a board session, where each sits
on the head from a session in the rig, and the crop box each gives the encoder — written as the headset
calibration file the SDK reads (`hmdtrack run --calibration`, docs/calibration.md).

    .venv/bin/python samples/python/calibrate_headset.py --session tests/fixtures/sim-calibration --out headset.yaml
    .venv/bin/python samples/python/calibrate_headset.py --session SESSION --board-session BOARD --out headset.yaml

A session is a recording of the rig's cameras and the headset's together while a ChArUco board moves through the
face region (`hmdtrack simulate --calibration-board --rig N` makes one); its rig cameras must be calibrated (their
sensor.yaml), the headset cameras' lenses are taken from the board session when one is given, else from the
session's own sensor.yaml. One line per camera on stdout: its views, reprojection error, 1σ of its pose, its crop
box, and its error against the recording's ground truth where it has one.
"""

from __future__ import annotations

import argparse
import sys

import hmdtrack
import numpy as np
from hmdtrack_calibration import CalibrationError
from hmdtrack_calibration.boards import Board
from hmdtrack_calibration.extrinsics import calibrate_board
from hmdtrack_calibration.geometry import CameraModel, rotation_angle_deg
from hmdtrack_calibration.headset_file import headset_calibration, write_headset_calibration
from hmdtrack_calibration.intrinsics import calibrate_intrinsics
from hmdtrack_calibration.session import load_session


def lenses(board_session: str, board: Board | None) -> dict[str, CameraModel]:
    """Each headset camera's intrinsics and distortion, calibrated on the board's views in a board session."""
    reader = hmdtrack.RecordingReader(board_session)
    board = board or Board.from_metadata(dict(reader.info.metadata), f"{board_session}/hmdtrack.yaml")
    out = {}
    for role in hmdtrack.ROLES:
        camera = reader.camera_for_role(role)
        views = {f"{role} {k}": board.detect(reader.read_image(camera, k)) for k in range(reader.frame_count(camera))}
        c = reader.cameras[camera]
        result = calibrate_intrinsics(views, board, (c.width, c.height))
        print(f"{role} lens: rms {result.rms:.3f} px over {len(result.views_used)} views", file=sys.stderr)
        out[role] = CameraModel.from_intrinsics(c.width, c.height, [result.K[0, 0], result.K[1, 1], result.K[0, 2],
                                                                    result.K[1, 2]], result.dist)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", required=True, help="the rig and headset cameras seeing a board")
    ap.add_argument("--board-session", help="the headset cameras seeing a board, for their lenses")
    ap.add_argument("--out", required=True, help="the headset calibration file to write")
    ap.add_argument("--board", help="the board, where the recordings' metadata do not describe it "
                                    "(`hmdtrack calibrate extrinsics --help`)")
    args = ap.parse_args()
    try:
        board = Board.parse(args.board) if args.board else None
        intrinsics = lenses(args.board_session, board) if args.board_session else None
        session = load_session(args.session, board=board, intrinsics=intrinsics)
        result = calibrate_board(session)
        calibration = headset_calibration(session, result)
        write_headset_calibration(args.out, calibration)
        reader = hmdtrack.RecordingReader(args.session)
        truth = reader.read_transforms("T_head_cam") if reader.has_groundtruth("T_head_cam.yaml") else {}
    except (CalibrationError, hmdtrack.Error) as e:
        print(f"calibrate_headset: {e}", file=sys.stderr)
        return 1
    except OSError as e:  # the output's folder missing or not writable
        print(f"calibrate_headset: {e.filename}: cannot write ({e.strerror})", file=sys.stderr)
        return 1
    for role, camera in calibration.cameras.items():
        crop = camera.crop
        line = (f"{role}: {camera.views_used} views, rms {camera.residual_px['rms']:.3f} px, "
                f"σ {max(camera.sigma_rotation_deg):.3f}° {max(camera.sigma_translation_mm):.3f} mm, "
                f"crop {crop.x},{crop.y} {crop.width}x{crop.height}")
        if role in truth:
            T = np.array(truth[role]).reshape(4, 4)
            line += (f"; against the ground truth {rotation_angle_deg(camera.T_head_cam[:3, :3], T[:3, :3]):.3f}° "
                     f"{1e3 * np.linalg.norm(camera.T_head_cam[:3, 3] - T[:3, 3]):.3f} mm")
        print(line)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

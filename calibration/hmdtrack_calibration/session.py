# SPDX-License-Identifier: Apache-2.0
"""What extrinsic calibration reads from a recording: the cameras, the tracked head pose per instant
and the board corners every camera saw at every instant."""

from __future__ import annotations

import csv
import sys
from dataclasses import dataclass, field
from pathlib import Path

import hmdtrack
import numpy as np

from .boards import Board, Detection
from .errors import CalibrationError
from .geometry import CameraModel
from .rigfile import RigCamera, load_rig, rig_from_recording

HEAD_POSE_COLUMNS = [f"T_rig_head_{r}{c}" for r in range(4) for c in range(4)]


@dataclass
class Session:
    recording: str
    board: Board | None
    rig: dict[str, RigCamera]
    headset: dict[str, CameraModel]            # role -> intrinsics
    nominal: dict[str, np.ndarray]             # role -> T_head_cam of the headset's design (sensor.yaml T_BS)
    instants: np.ndarray                       # int64 [K], ns
    T_rig_head: np.ndarray                     # [K, 4, 4]
    frames: dict[str, list[int | None]]        # camera -> row of its data.csv at each instant (None: no frame)
    camera_index: dict[str, int]               # camera -> index in the recording
    detections: dict[tuple[str, int], Detection] = field(default_factory=dict)  # (camera, instant) -> corners
    headset_id: str = ""


def read_head_pose(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A head-pose table: `#timestamp [ns]` then T_rig_head_00..33 (the recording format's ground-truth CSV)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{path}: cannot read the head-pose table ({e})") from None
    rows = list(csv.reader(lines))
    if not rows or [c.strip() for c in rows[0]] != ["#timestamp [ns]", *HEAD_POSE_COLUMNS]:
        raise CalibrationError(f"{path}:1: expected the header '#timestamp [ns],{','.join(HEAD_POSE_COLUMNS)}'")
    times, poses = [], []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != 17:
            raise CalibrationError(f"{path}:{n}: expected 17 fields, got {len(row)}")
        try:
            t = int(row[0])
            T = np.array([float(v) for v in row[1:]]).reshape(4, 4)
        except ValueError:
            raise CalibrationError(f"{path}:{n}: expected an integer timestamp and 16 numbers") from None
        if not np.all(np.isfinite(T)) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5):
            raise CalibrationError(f"{path}:{n}: T_rig_head is not a rigid transform")
        if times and t <= times[-1]:
            raise CalibrationError(f"{path}:{n}: timestamp {t} does not increase")
        times.append(t)
        poses.append(T)
    if not times:
        raise CalibrationError(f"{path}: no head poses")
    return np.array(times, np.int64), np.array(poses)


def load_session(recording: str | Path, *, board: Board | None = None, rig_file: str | Path | None = None,
                 head_pose: str | Path | None = None, intrinsics: dict[str, CameraModel] | None = None,
                 detect: bool = True, progress: bool = False) -> Session:
    """Reads a recording of rig and headset cameras; finds the board in every image when `detect`."""
    recording = str(recording)
    reader = hmdtrack.RecordingReader(recording)
    if board is None and detect:
        board = Board.from_metadata(dict(reader.info.metadata), f"{recording}/hmdtrack.yaml")
    rig = load_rig(rig_file) if rig_file is not None else rig_from_recording(reader)
    if not rig:
        raise CalibrationError(f"{recording}: no rig cameras (role: rig) and no --rig file given")
    names = {c.name: i for i, c in enumerate(reader.cameras)}
    missing = [n for n in rig if n not in names]
    if missing:
        raise CalibrationError(f"{rig_file or recording}: rig cameras {missing} are not in the recording "
                               f"(it has {sorted(names)})")
    roles = {c.name: c.role for c in reader.cameras if c.role in hmdtrack.ROLES}
    headset_named = [n for n in rig if n in roles]
    if headset_named:
        raise CalibrationError(f"{rig_file or recording}: rig cameras {headset_named} are headset cameras of "
                               f"{recording} ({', '.join(f'{n}: role {roles[n]}' for n in headset_named)}); a rig "
                               f"file names the rig's camera folders")
    unknown = sorted(set(intrinsics or {}) - set(roles.values()))
    if unknown:
        raise CalibrationError(f"--intrinsics {', '.join(unknown)}: not a headset camera of {recording} (it has "
                               f"{', '.join(sorted(roles.values()))})")
    headset, nominal, index = {}, {}, {n: names[n] for n in rig}
    for i, c in enumerate(reader.cameras):
        if c.role in hmdtrack.ROLES:
            model = (intrinsics or {}).get(c.role)
            if model is not None and (model.width, model.height) != (c.width, c.height):
                raise CalibrationError(f"--intrinsics {c.role}: calibrated at {model.width}x{model.height}, the "
                                       f"recording's {c.role} camera ({c.name}) is {c.width}x{c.height}")
            headset[c.role] = model or CameraModel.from_intrinsics(c.width, c.height, c.intrinsics,
                                                                   c.distortion or [0, 0, 0, 0])
            nominal[c.role] = np.array(c.T_BS, np.float64).reshape(4, 4)
            index[c.role] = i
    if not headset:
        raise CalibrationError(f"{recording}: no headset cameras (roles {', '.join(hmdtrack.ROLES)})")
    if head_pose is not None:
        instants, T_rig_head = read_head_pose(head_pose)
    elif reader.has_groundtruth("head_pose.csv"):
        cols, instants, values = reader.read_groundtruth("head_pose")
        if list(cols) != HEAD_POSE_COLUMNS:
            raise CalibrationError(f"{recording}/groundtruth/head_pose.csv: expected columns {HEAD_POSE_COLUMNS}")
        T_rig_head = values.reshape(-1, 4, 4)
    else:
        raise CalibrationError(f"{recording}: no tracked head pose (groundtruth/head_pose.csv); give --head-pose")
    frames = {}
    for name, i in index.items():
        cam = reader.cameras[i]
        ts = reader.timestamps(i)
        tol = hmdtrack.tolerance_for_rate(cam.rate_hz)
        rows: list[int | None] = []
        for t in instants:
            j = int(np.searchsorted(ts, t))
            best = min((k for k in (j - 1, j) if 0 <= k < len(ts)), key=lambda k: abs(int(ts[k]) - int(t)),
                       default=None)
            rows.append(best if best is not None and abs(int(ts[best]) - int(t)) <= tol else None)
        frames[name] = rows
    session = Session(recording, board, rig, headset, nominal, instants, T_rig_head, frames, index,
                      headset_id=reader.info.headset_id)
    if detect:
        jobs = [(name, k, row) for name, rows in frames.items() for k, row in enumerate(rows) if row is not None]
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(jobs), desc="corners", unit="image", file=sys.stderr)
        for name, k, row in jobs:
            image = reader.read_image(index[name], row)
            session.detections[(name, k)] = board.detect(image)
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
    return session

# SPDX-License-Identifier: Apache-2.0
"""The capture rig's calibration: per rig camera intrinsics, distortion and T_rig_cam.

The project's format (docs/calibration.md), YAML:

    format: hmdtrack-rig
    version: 1
    cameras:
      cam3:                                   # the camera's folder in recordings (mav0/cam3)
        resolution: [800, 600]                # width, height
        intrinsics: [fx, fy, cx, cy]          # pixels
        distortion_model: radial-tangential   # OpenCV k1, k2, p1, p2[, k3]
        distortion_coefficients: [k1, k2, p1, p2]
        T_rig_cam: [16 numbers]               # 4x4 row-major, metres

Imported: Kalibr's camchain YAML (`cam0: {intrinsics, distortion_coeffs, resolution, T_cn_cnm1}`, the
rig frame is cam0's unless a camera gives `T_rig_cam`), and the rig cameras of a recording
(their sensor.yaml: intrinsics and T_BS = T_rig_cam).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .errors import CalibrationError
from .geometry import CameraModel, inv

FORMAT = "hmdtrack-rig"
VERSION = 1


@dataclass
class RigCamera:
    name: str
    model: CameraModel
    T_rig_cam: np.ndarray


def _numbers(value, n: int | tuple[int, ...], where: str) -> np.ndarray:
    counts = (n,) if isinstance(n, int) else n
    if isinstance(value, list) and value and all(isinstance(v, list) for v in value):
        value = [x for row in value for x in row]  # Kalibr writes matrices as lists of rows
    if not isinstance(value, list) or len(value) not in counts:
        raise CalibrationError(f"{where}: expected a list of {' or '.join(map(str, counts))} numbers, got {value!r}")
    try:
        arr = np.array([float(v) for v in value])
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: expected numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{where}: numbers must be finite, got {value!r}")
    return arr


def _transform(value, where: str) -> np.ndarray:
    T = _numbers(value, 16, where).reshape(4, 4)
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) \
            or np.linalg.det(R) < 0:
        raise CalibrationError(f"{where}: not a rigid transform (rotation part must be orthonormal, last row 0 0 0 1)")
    return T


def _camera(entry, where: str, pose_key: str) -> tuple[CameraModel, np.ndarray | None]:
    if not isinstance(entry, dict):
        raise CalibrationError(f"{where}: expected a mapping of camera fields")
    for key in ("resolution", "intrinsics"):
        if key not in entry:
            raise CalibrationError(f"{where}: missing field '{key}'")
    width, height = (int(v) for v in _numbers(entry["resolution"], 2, f"{where}.resolution"))
    if not (1 <= width <= 65535 and 1 <= height <= 65535):
        raise CalibrationError(f"{where}.resolution: {width}x{height} is not an image size")
    intr = _numbers(entry["intrinsics"], 4, f"{where}.intrinsics")
    if intr[0] <= 0 or intr[1] <= 0:
        raise CalibrationError(f"{where}.intrinsics: focal lengths must be positive, got {intr[:2].tolist()}")
    model_key = "distortion_model"
    coeff_key = "distortion_coefficients" if "distortion_coefficients" in entry else "distortion_coeffs"
    dist_model = entry.get(model_key, "radial-tangential")
    if dist_model not in ("radial-tangential", "radtan", "none"):
        raise CalibrationError(f"{where}.{model_key}: {dist_model!r} is not supported (radial-tangential)")
    dist = np.zeros(4) if dist_model == "none" else _numbers(entry.get(coeff_key, [0, 0, 0, 0]), (4, 5),
                                                                 f"{where}.{coeff_key}")
    pose = _transform(entry[pose_key], f"{where}.{pose_key}") if pose_key in entry else None
    return CameraModel.from_intrinsics(width, height, intr, dist), pose


def read_yaml(path: Path, what: str):
    """A YAML file's document; errors name the file and say what it was read as."""
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read the {what} ({e.strerror})") from None
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        mark = getattr(e, "problem_mark", None)  # where the parser stopped, as the SDK's reader says it
        where = f"{path}:{mark.line + 1}" if mark is not None else f"{path}"
        raise CalibrationError(f"{where}: not valid YAML ({str(e).splitlines()[0]})") from None


def load_rig(path: str | Path) -> dict[str, RigCamera]:
    """A rig file in the project's format or Kalibr's camchain format."""
    path = Path(path)
    doc = read_yaml(path, "rig calibration")
    if not isinstance(doc, dict) or not doc:
        raise CalibrationError(f"{path}: expected a mapping (format: {FORMAT}, or a Kalibr camchain)")
    if doc.get("format") == FORMAT:
        if doc.get("version") != VERSION:
            raise CalibrationError(f"{path}: version: expected {VERSION}, got {doc.get('version')!r}")
        cams = doc.get("cameras")
        if not isinstance(cams, dict) or not cams:
            raise CalibrationError(f"{path}: cameras: expected a mapping of at least one camera")
        rig = {}
        for name, entry in cams.items():
            model, T = _camera(entry, f"{path}: cameras.{name}", "T_rig_cam")
            if T is None:
                raise CalibrationError(f"{path}: cameras.{name}: missing field 'T_rig_cam'")
            rig[str(name)] = RigCamera(str(name), model, T)
        return rig
    if all(str(k).startswith("cam") for k in doc):
        return _kalibr(doc, path)
    raise CalibrationError(f"{path}: neither a '{FORMAT}' file (field 'format') nor a Kalibr camchain "
                           "(cam0, cam1, ...)")


def _kalibr(doc: dict, path: Path) -> dict[str, RigCamera]:
    """Kalibr chains cameras: T_cn_cnm1 maps points from camera n-1 to camera n."""
    names = sorted(doc, key=lambda k: int(k[3:]) if k[3:].isdigit() else 1 << 30)
    if names[0] != "cam0" or any(not n[3:].isdigit() for n in names):
        raise CalibrationError(f"{path}: Kalibr camchain cameras must be cam0, cam1, ... (got {names})")
    rig: dict[str, RigCamera] = {}
    T_cam0_prev = np.eye(4)  # T_cam0_cam(n-1)
    for i, name in enumerate(names):
        if name != f"cam{i}":
            raise CalibrationError(f"{path}: Kalibr camchain skips cam{i}")
        entry = doc[name]
        model, _ = _camera(entry, f"{path}: {name}", "T_cn_cnm1")
        if i == 0:
            T_cam0_cam = np.eye(4)
        else:
            if not isinstance(entry, dict) or "T_cn_cnm1" not in entry:
                raise CalibrationError(f"{path}: {name}: missing field 'T_cn_cnm1'")
            T_cn_cnm1 = _transform(entry["T_cn_cnm1"], f"{path}: {name}.T_cn_cnm1")
            T_cam0_cam = T_cam0_prev @ inv(T_cn_cnm1)
        if entry.get("camera_model", "pinhole") != "pinhole":
            raise CalibrationError(f"{path}: {name}.camera_model: only 'pinhole' is supported, got "
                                   f"{entry.get('camera_model')!r}")
        rig[name] = RigCamera(name, model, T_cam0_cam)
        T_cam0_prev = T_cam0_cam
    return rig


def rig_from_recording(reader) -> dict[str, RigCamera]:
    """The rig cameras of a recording (role rig), as their sensor.yaml describes them."""
    rig = {}
    for c in reader.cameras:
        if c.role != "rig":
            continue
        model = CameraModel.from_intrinsics(c.width, c.height, c.intrinsics, c.distortion or [0, 0, 0, 0])
        rig[c.name] = RigCamera(c.name, model, np.array(c.T_BS, np.float64).reshape(4, 4))
    return rig


def write_rig(path: str | Path, rig: dict[str, RigCamera]) -> None:
    cams = {}
    for name, cam in rig.items():
        cams[name] = {"resolution": [cam.model.width, cam.model.height], "intrinsics": cam.model.intrinsics,
                      "distortion_model": "radial-tangential",
                      "distortion_coefficients": [float(v) for v in cam.model.dist],
                      "T_rig_cam": [float(v) for v in cam.T_rig_cam.ravel()]}
    text = "# hmdtrack rig calibration (docs/calibration.md); T_A_B maps points from B to A, metres\n"
    text += yaml.safe_dump({"format": FORMAT, "version": VERSION, "cameras": cams}, sort_keys=False,
                           default_flow_style=None, width=1000)
    Path(path).write_text(text, encoding="utf-8")

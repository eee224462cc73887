# SPDX-License-Identifier: Apache-2.0
"""The headset calibration file (ARCHITECTURE.md's contract, docs/calibration.md): per headset camera
its intrinsics, T_head_cam (and T_rig_cam at the session's reference instant), how sure they are,
and the crop box the encoder takes from its images.

    format: hmdtrack-headset-calibration
    version: 1
    headset_id: sim-0
    method: board | landmarks
    T_rig_head: [16 numbers]        # the tracked head pose at the reference instant
    cameras:
      mouth:
        resolution: [200, 200]
        camera_model: pinhole
        intrinsics: [fx, fy, cx, cy]
        distortion_model: radial-tangential
        distortion_coefficients: [k1, k2, p1, p2]
        T_head_cam: [16 numbers]    # 4x4 row-major, metres; maps camera points to the head frame
        T_rig_cam: [16 numbers]     # = T_rig_head · T_head_cam at the reference instant
        sigma_rotation_deg: [3]     # 1σ about the head frame's x, y, z
        sigma_translation_mm: [3]   # 1σ along the head frame's x, y, z
        residual_px: {rms, median, p95, max, observations, rejected}
        views_used: 14
        views_rejected: 1
        crop: {x: 20, y: 12, width: 160, height: 160, rotation_deg: 0, flip: none}
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from hmdtrack.files import write_text_whole

from .errors import CalibrationError
from .geometry import CameraModel, inv
from .rigfile import _camera, _numbers, _transform, read_yaml

FORMAT = "hmdtrack-headset-calibration"
VERSION = 1
FLIPS = ("none", "horizontal", "vertical", "both")

# Regions of interest in the head frame (x to the subject's left, y up, z out of the face; origin
# between the eyeball centres), as spheres: centre (m), radius (m). What each encoder branch looks at.
DEFAULT_ROI = {
    "mouth": ((0.0, -0.072, 0.012), 0.034),
    "eye_left": ((0.032, 0.0, 0.004), 0.019),
    "eye_right": ((-0.032, 0.0, 0.004), 0.019),
}


@dataclass
class Crop:
    x: int
    y: int
    width: int
    height: int
    rotation_deg: float = 0.0
    flip: str = "none"

    def as_dict(self) -> dict:
        return {"x": self.x, "y": self.y, "width": self.width, "height": self.height,
                "rotation_deg": float(self.rotation_deg), "flip": self.flip}


@dataclass
class HeadsetCamera:
    role: str
    model: CameraModel
    T_head_cam: np.ndarray
    crop: Crop
    sigma_rotation_deg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sigma_translation_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    residual_px: dict = field(default_factory=dict)
    views_used: int = 0
    views_rejected: int = 0


@dataclass
class HeadsetCalibration:
    cameras: dict[str, HeadsetCamera]
    T_rig_head: np.ndarray
    headset_id: str = ""
    method: str = ""


def crop_box(model: CameraModel, T_head_cam: np.ndarray, centre, radius: float, aspect: float = 1.0) -> Crop:
    """The smallest box of the given aspect (width / height) around a region of interest's image, kept
    inside the image (shifted, then shrunk if it is larger than the image)."""
    centre = np.asarray(centre, float)
    g = np.random.default_rng(0).normal(size=(400, 3))
    pts = centre + radius * g / np.linalg.norm(g, axis=1, keepdims=True)
    T_cam_head = inv(T_head_cam)
    front = model.in_front(T_cam_head, pts)
    if front.sum() < 10:
        raise CalibrationError(f"the region of interest {centre.tolist()} ± {radius} m is behind the camera")
    px = model.project(T_cam_head, pts[front])
    lo, hi = px.min(0), px.max(0)
    cx, cy = (lo + hi) / 2
    w, h = hi - lo
    if w / h < aspect:
        w = h * aspect
    else:
        h = w / aspect
    scale = min(1.0, model.width / w, model.height / h)
    w, h = w * scale, h * scale
    x0 = float(np.clip(cx - w / 2, 0, model.width - w))
    y0 = float(np.clip(cy - h / 2, 0, model.height - h))
    W, H = int(np.floor(w)), int(np.floor(h))
    return Crop(int(round(x0)) if int(round(x0)) + W <= model.width else model.width - W,
                int(round(y0)) if int(round(y0)) + H <= model.height else model.height - H, W, H)


def headset_calibration(session, result, rois: dict | None = None) -> HeadsetCalibration:
    """The headset calibration of an extrinsics result (`calibrate_board`, `calibrate_landmarks`) on its session:
    each camera's pose and how sure it is, and the crop box around its region of interest (`rois`: role → (centre
    in the head frame in m, radius in m); DEFAULT_ROI for the roles not given)."""
    rois = {**DEFAULT_ROI, **(rois or {})}
    cams = {}
    for role, c in result.cameras.items():
        centre, radius = rois[role]
        cams[role] = HeadsetCamera(role, c.model, c.T_head_cam, crop_box(c.model, c.T_head_cam, centre, radius),
                                   c.sigma_rotation_deg, c.sigma_translation_mm, c.residuals, len(c.views_used),
                                   len(c.views_rejected))
    return HeadsetCalibration(cams, session.T_rig_head[0], session.headset_id, result.method)


def _fmt(v):
    return [float(x) for x in np.asarray(v).ravel()]


def write_headset_calibration(path: str | Path, cal: HeadsetCalibration) -> None:
    cams = {}
    for role, c in cal.cameras.items():
        cams[role] = {
            "resolution": [c.model.width, c.model.height], "camera_model": "pinhole",
            "intrinsics": c.model.intrinsics, "distortion_model": "radial-tangential",
            "distortion_coefficients": _fmt(c.model.dist), "T_head_cam": _fmt(c.T_head_cam),
            "T_rig_cam": _fmt(cal.T_rig_head @ c.T_head_cam),
            "sigma_rotation_deg": _fmt(c.sigma_rotation_deg), "sigma_translation_mm": _fmt(c.sigma_translation_mm),
            "residual_px": {k: (None if v is None else (int(v) if k in ("observations", "rejected") else float(v)))
                            for k, v in c.residual_px.items()},
            "views_used": int(c.views_used), "views_rejected": int(c.views_rejected), "crop": c.crop.as_dict(),
        }
    doc = {"format": FORMAT, "version": VERSION, "headset_id": cal.headset_id, "method": cal.method,
           "T_rig_head": _fmt(cal.T_rig_head), "cameras": cams}
    text = "# hmdtrack headset calibration (docs/calibration.md); T_A_B maps points from B to A, metres\n"
    text += yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=1000)
    write_text_whole(path, text)  # a file at `path` is a whole calibration


def read_headset_calibration(path: str | Path) -> HeadsetCalibration:
    path = Path(path)
    doc = read_yaml(path, "headset calibration")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise CalibrationError(f"{path}: format: expected '{FORMAT}'")
    if doc.get("version") != VERSION:
        raise CalibrationError(f"{path}: version: expected {VERSION}, got {doc.get('version')!r}")
    if "T_rig_head" not in doc:
        raise CalibrationError(f"{path}: missing field 'T_rig_head'")
    T_rig_head = _transform(doc["T_rig_head"], f"{path}: T_rig_head")
    cams_doc = doc.get("cameras")
    if not isinstance(cams_doc, dict) or not cams_doc:
        raise CalibrationError(f"{path}: cameras: expected a mapping of headset cameras")
    cams = {}
    for role, entry in cams_doc.items():
        where = f"{path}: cameras.{role}"
        if role not in DEFAULT_ROI:
            raise CalibrationError(f"{where}: not a headset camera role (expected one of {', '.join(DEFAULT_ROI)})")
        model, T = _camera(entry, where, "T_head_cam")
        if T is None:
            raise CalibrationError(f"{where}: missing field 'T_head_cam'")
        crop_doc = entry.get("crop")
        if not isinstance(crop_doc, dict):
            raise CalibrationError(f"{where}.crop: expected a mapping {{x, y, width, height, rotation_deg, flip}}")
        try:
            crop = Crop(int(crop_doc["x"]), int(crop_doc["y"]), int(crop_doc["width"]), int(crop_doc["height"]),
                        float(crop_doc.get("rotation_deg", 0.0)), str(crop_doc.get("flip", "none")))
        except (KeyError, TypeError, ValueError) as e:
            raise CalibrationError(f"{where}.crop: expected integers x, y, width, height ({e})") from None
        if crop.width < 1 or crop.height < 1 or crop.x < 0 or crop.y < 0 or crop.x + crop.width > model.width \
                or crop.y + crop.height > model.height:
            raise CalibrationError(f"{where}.crop: box {crop.x},{crop.y} {crop.width}x{crop.height} does not lie "
                                   f"inside the {model.width}x{model.height} image")
        if crop.flip not in FLIPS:
            raise CalibrationError(f"{where}.crop.flip: expected one of {', '.join(FLIPS)}, got {crop.flip!r}")
        sr = _numbers(entry.get("sigma_rotation_deg", [0, 0, 0]), 3, f"{where}.sigma_rotation_deg")
        st = _numbers(entry.get("sigma_translation_mm", [0, 0, 0]), 3, f"{where}.sigma_translation_mm")
        cams[role] = HeadsetCamera(role, model, T, crop, sr, st, dict(entry.get("residual_px") or {}),
                                   int(entry.get("views_used", 0)), int(entry.get("views_rejected", 0)))
    return HeadsetCalibration(cams, T_rig_head, str(doc.get("headset_id", "")), str(doc.get("method", "")))

# SPDX-License-Identifier: Apache-2.0
"""Synthetic headset views (paper §5.1): each headset camera's image rendered from the capture rig.

For every pixel of a headset camera, the ray is cast into the tracked mesh (a z-buffered rasterization
of its triangles through the calibrated camera, lens distortion included); the surface point it hits
takes its intensity from the rig camera that sees that point best — not occluded there (the point's
depth agrees with the rig camera's own z-buffer of the mesh), facing it most squarely, at the finest
resolution (pixels per metre). The views are written as a `synthetic` recording in the project's
format, with the source's ground truth (z, expression) carried over for the instants rendered.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import hmdtrack
import numpy as np
from hmdtrack.files import folder_built_beside
from hmdtrack.mesh import Mesh, read_ply

from .errors import CalibrationError
from .geometry import CameraModel, inv
from .headset_file import read_headset_calibration
from .rigfile import load_rig, rig_from_recording
from .session import read_head_pose

OCCLUSION_TOLERANCE_M = 0.0015   # a point is seen by a rig camera if it is no further than this behind its z-buffer
MIN_FACING = 0.15                # cos of the largest angle between the surface normal and a rig camera's view
MAX_BOX = 64                     # triangles whose screen box is larger are split until they fit


@dataclass
class Raster:
    triangle: np.ndarray   # int [H, W], -1 where no triangle
    bary: np.ndarray       # float [H, W, 3]
    depth: np.ndarray      # float [H, W], inf where no triangle


def rasterize(model: CameraModel, T_cam_X: np.ndarray, mesh: Mesh) -> Raster:
    """The nearest triangle at every pixel centre (pixel (u, v) is centred on integer u, v), with its
    barycentric coordinates and depth (z in the camera frame)."""
    W, H = model.width, model.height
    p_cam = mesh.vertices @ T_cam_X[:3, :3].T + T_cam_X[:3, 3]
    z = p_cam[:, 2]
    front = z > 1e-4
    px = np.full((len(p_cam), 2), np.nan)
    if front.any():
        px[front] = cv2.projectPoints(p_cam[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), model.K,
                                      model.dist)[0].reshape(-1, 2)
    face_ids = np.nonzero(front[mesh.faces].all(1))[0]   # index into mesh.faces of each face kept
    faces = mesh.faces[face_ids]
    tri = px[faces]                                   # [M, 3, 2]
    lo = np.ceil(tri.min(1)).astype(np.int64)
    hi = np.floor(tri.max(1)).astype(np.int64)
    keep = (hi[:, 0] >= 0) & (hi[:, 1] >= 0) & (lo[:, 0] < W) & (lo[:, 1] < H) & (hi >= lo).all(1)
    ids = np.nonzero(keep)[0]
    lo, hi = np.clip(lo[ids], 0, [W - 1, H - 1]), np.clip(hi[ids], 0, [W - 1, H - 1])
    size = (hi - lo).max(1) + 1
    flat_all, depth_all, tri_all, bary_all = [], [], [], []
    s = 1
    while len(ids):
        pick = size <= s
        if pick.any() or s >= MAX_BOX:
            sel = pick if s < MAX_BOX else np.ones(len(ids), bool)
            t_ids, t_lo = ids[sel], lo[sel]
            oy, ox = np.mgrid[0:s, 0:s]
            cx = t_lo[:, 0, None] + ox.ravel()[None]        # [T, s*s]
            cy = t_lo[:, 1, None] + oy.ravel()[None]
            a, b, c = (tri[t_ids, k][:, None, :] for k in range(3))
            area = ((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
                    - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))
            w0 = (b[..., 0] - cx) * (c[..., 1] - cy) - (b[..., 1] - cy) * (c[..., 0] - cx)
            w1 = (c[..., 0] - cx) * (a[..., 1] - cy) - (c[..., 1] - cy) * (a[..., 0] - cx)
            with np.errstate(divide="ignore", invalid="ignore"):
                l0, l1 = w0 / area, w1 / area
            l2 = 1 - l0 - l1
            inside = (np.abs(area) > 1e-12) & (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9) & (cx < W) & (cy < H)
            r, q = np.nonzero(inside)
            fz = z[faces[t_ids[r]]]                         # [K, 3]
            lam = np.stack([l0[r, q], l1[r, q], l2[r, q]], 1)
            flat_all.append(cy[r, q] * W + cx[r, q])
            depth_all.append((lam * fz).sum(1))
            tri_all.append(face_ids[t_ids[r]])
            bary_all.append(lam)
            ids, lo, hi, size = ids[~sel], lo[~sel], hi[~sel], size[~sel]
        s *= 2
    triangle = np.full(H * W, -1, np.int64)
    bary = np.zeros((H * W, 3))
    depth = np.full(H * W, np.inf)
    if flat_all:
        flat, dep = np.concatenate(flat_all), np.concatenate(depth_all)
        order = np.lexsort((dep, flat))
        first = order[np.r_[True, flat[order][1:] != flat[order][:-1]]]
        triangle[flat[first]] = np.concatenate(tri_all)[first]
        bary[flat[first]] = np.concatenate(bary_all)[first]
        depth[flat[first]] = dep[first]
    return Raster(triangle.reshape(H, W), bary.reshape(H, W, 3), depth.reshape(H, W))


@dataclass
class RigView:
    """One rig camera at one instant: its calibration, its image and its z-buffer of the mesh (made
    once per instant, shared by every headset camera rendered from it)."""
    model: CameraModel
    T_rig_cam: np.ndarray
    image: np.ndarray
    depth: np.ndarray

    @classmethod
    def of(cls, model: CameraModel, T_rig_cam: np.ndarray, image: np.ndarray, mesh: Mesh) -> RigView:
        return cls(model, T_rig_cam, image, rasterize(model, inv(T_rig_cam), mesh).depth)


def render_view(mesh: Mesh, model: CameraModel, T_rig_cam: np.ndarray, rig: list[RigView]
                ) -> tuple[np.ndarray, np.ndarray]:
    """One synthetic view: (image float32 [H, W], valid mask)."""
    r = rasterize(model, inv(T_rig_cam), mesh)
    hit = r.triangle >= 0
    tri = mesh.faces[r.triangle[hit]]
    P = (mesh.vertices[tri] * r.bary[hit][..., None]).sum(1)               # rig frame
    e1 = mesh.vertices[tri[:, 1]] - mesh.vertices[tri[:, 0]]
    e2 = mesh.vertices[tri[:, 2]] - mesh.vertices[tri[:, 0]]
    normal = np.cross(e1, e2)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-15)
    to_cam = T_rig_cam[:3, 3] - P
    normal *= np.sign((normal * to_cam).sum(1, keepdims=True))                # towards the headset camera
    best = np.full(len(P), -np.inf)
    value = np.zeros(len(P), np.float32)
    for view in rig:
        rig_model, T_rig_r, image, zbuf = view.model, view.T_rig_cam, view.image, view.depth
        T_r_rig = inv(T_rig_r)
        p_r = P @ T_r_rig[:3, :3].T + T_r_rig[:3, 3]
        ok = p_r[:, 2] > 1e-4
        uv = np.full((len(P), 2), -1.0)
        uv[ok] = cv2.projectPoints(p_r[ok].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), rig_model.K,
                                   rig_model.dist)[0].reshape(-1, 2)
        ui, vi = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
        ok &= (ui >= 0) & (vi >= 0) & (ui < rig_model.width) & (vi < rig_model.height)
        ok[ok] &= p_r[ok, 2] <= zbuf[vi[ok], ui[ok]] + OCCLUSION_TOLERANCE_M
        view = T_rig_r[:3, 3] - P
        dist = np.linalg.norm(view, axis=1)
        facing = (normal * view).sum(1) / np.maximum(dist, 1e-12)
        ok &= facing > MIN_FACING
        score = facing * rig_model.K[0, 0] / np.maximum(dist, 1e-12)
        better = ok & (score > best)
        if better.any():
            sample = cv2.remap(image.astype(np.float32), uv[better, 0].astype(np.float32).reshape(-1, 1),
                               uv[better, 1].astype(np.float32).reshape(-1, 1), cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE).ravel()
            value[better] = sample
            best[better] = score[better]
    image = np.zeros((model.height, model.width), np.float32)
    valid = np.zeros((model.height, model.width), bool)
    seen = np.isfinite(best)
    ys, xs = np.nonzero(hit)
    image[ys[seen], xs[seen]] = value[seen]
    valid[ys[seen], xs[seen]] = True
    return image, valid


def render_synthetic(args) -> Path:
    if args.frames < 0:
        raise CalibrationError(f"--frames must be 0 (every instant) or more, got {args.frames}")
    reader = hmdtrack.RecordingReader(str(args.recording))
    cal = read_headset_calibration(args.calibration)
    rig = load_rig(args.rig) if args.rig else rig_from_recording(reader)
    if not rig:
        raise CalibrationError(f"{args.recording}: no rig cameras (role: rig) and no --rig file given")
    if args.head_pose:
        instants, T_rig_head = read_head_pose(args.head_pose)
    elif reader.has_groundtruth("head_pose.csv"):
        _, instants, values = reader.read_groundtruth("head_pose")
        T_rig_head = values.reshape(-1, 4, 4)
    else:
        raise CalibrationError(f"{args.recording}: no tracked head pose (groundtruth/head_pose.csv); give --head-pose")
    mesh_dir = Path(args.mesh) if args.mesh else Path(args.recording) / "groundtruth" / "mesh"
    if not mesh_dir.is_dir():
        give = "" if args.mesh else "; give --mesh"
        raise CalibrationError(f"{mesh_dir}: no tracked mesh folder (one <timestamp>.ply per instant){give}")
    index = {c.name: i for i, c in enumerate(reader.cameras)}
    missing = [n for n in rig if n not in index]
    if missing:
        raise CalibrationError(f"rig cameras {missing} are not in {args.recording}")
    stamps = {n: reader.timestamps(index[n]) for n in rig}
    roles = [r for r in hmdtrack.ROLES if r in cal.cameras]
    rate = max(reader.cameras[index[n]].rate_hz for n in rig)
    tol = hmdtrack.tolerance_for_rate(rate)
    jobs = []
    for k, t in enumerate(instants):
        if not (mesh_dir / f"{t}.ply").exists():
            continue
        rows = {}
        for n, ts in stamps.items():
            j = int(np.argmin(np.abs(ts - t))) if len(ts) else -1
            if j >= 0 and abs(int(ts[j]) - int(t)) <= tol:
                rows[n] = j
        if rows:
            jobs.append((k, int(t), rows))
    if args.frames:
        jobs = jobs[:args.frames]
    if not jobs:
        raise CalibrationError(f"{mesh_dir}: no instant has both a mesh (<timestamp>.ply) and rig frames")
    info = hmdtrack.RecordingInfo()
    info.domain = "synthetic"
    info.headset_id = cal.headset_id or reader.info.headset_id
    info.metadata = {"rendered_by": "hmdtrack calibrate render-synthetic", "source": str(args.recording),
                     "calibration": str(args.calibration)}
    overlay_dir = Path(args.overlay) if args.overlay else None
    if overlay_dir:
        overlay_dir.mkdir(parents=True, exist_ok=True)
    headset_index = {c.role: i for i, c in enumerate(reader.cameras) if c.role in hmdtrack.ROLES}
    written = []
    from tqdm import tqdm

    # Made beside --out and renamed once whole: a render that fails half-way (a bad mesh) leaves nothing at --out.
    target = Path(args.out)
    if target.exists() and not (target.is_dir() and not any(target.iterdir())):
        raise CalibrationError(f"--out {target}: already exists; refusing to overwrite it")
    with folder_built_beside(target) as partial, hmdtrack.RecordingWriter(str(partial), info) as writer:
        cam_ids = {}
        for role in roles:
            c = cal.cameras[role]
            ci = hmdtrack.CameraInfo()
            ci.role = role
            ci.width, ci.height, ci.rate_hz = c.model.width, c.model.height, rate
            ci.intrinsics = c.model.intrinsics
            ci.distortion = [float(v) for v in c.model.dist]
            ci.T_BS = [float(v) for v in c.T_head_cam.ravel()]
            cam_ids[role] = writer.add_camera(ci)
        for k, t, rows in tqdm(jobs, desc="render-synthetic", unit="instant", file=sys.stderr):
            mesh = read_ply(mesh_dir / f"{t}.ply")
            rig_views = [RigView.of(cam.model, cam.T_rig_cam, reader.read_image(index[n], rows[n]), mesh)
                         for n, cam in rig.items() if n in rows]
            for role in roles:
                c = cal.cameras[role]
                image, valid = render_view(mesh, c.model, T_rig_head[k] @ c.T_head_cam, rig_views)
                out = np.clip(np.rint(image), 0, 255).astype(np.uint8)
                writer.write_frame(cam_ids[role], t, out)
                if overlay_dir and role in headset_index:
                    _overlay(overlay_dir / f"{role}_{t}.png", reader, headset_index[role], t, tol, out, valid)
            written.append(t)
        times = np.array(written, np.int64)
        for name in ("z", "expression"):
            if reader.has_groundtruth(f"{name}.csv"):
                cols, truth_t, values = reader.read_groundtruth(name)
                pick = [int(np.argmin(np.abs(truth_t - t))) for t in times]
                ok = [abs(int(truth_t[p]) - int(t)) <= tol for p, t in zip(pick, times)]
                sel = [p for p, good in zip(pick, ok) if good]
                if sel:
                    writer.write_groundtruth(name, list(cols), times[np.array(ok)], values[sel])
    print(f"wrote {args.out} ({len(written)} instants x {len(roles)} cameras)", file=sys.stderr)
    return target


def _overlay(path: Path, reader, cam: int, t: int, tol: int, synthetic: np.ndarray, valid: np.ndarray) -> None:
    """The real headset frame in gray with the synthetic view's edges on it in green (a visual check
    of the calibration: edges that sit on the real image's edges)."""
    ts = reader.timestamps(cam)
    j = int(np.argmin(np.abs(ts - t))) if len(ts) else -1
    if j < 0 or abs(int(ts[j]) - t) > tol:
        return
    real = reader.read_image(cam, j)
    if real.dtype != np.uint8:
        real = (real >> 8).astype(np.uint8)
    edges = cv2.Canny(cv2.GaussianBlur(synthetic, (0, 0), 1.0), 20, 60) > 0
    edges &= cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    rgb = cv2.cvtColor(real, cv2.COLOR_GRAY2BGR)
    rgb[edges] = (0, 255, 0)
    cv2.imwrite(str(path), np.hstack([rgb, cv2.cvtColor(synthetic, cv2.COLOR_GRAY2BGR)]))

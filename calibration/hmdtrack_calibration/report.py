# SPDX-License-Identifier: Apache-2.0
"""The calibration report: an HTML page with PNGs (matplotlib, headless) of residuals per view and per
camera, corner coverage per image, board and camera poses in 3D, and what was rejected."""

from __future__ import annotations

import html
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .errors import CalibrationError
from .extrinsics import ExtrinsicsResult, check_calibration
from .headset_file import HeadsetCalibration
from .session import Session

RESIDUAL_GAIN = 30  # residual arrows on the coverage maps are drawn this many times longer


def write_report(out: str | Path, session: Session, cal: HeadsetCalibration, result: ExtrinsicsResult | None) -> Path:
    out = Path(out)
    checked = result is None  # a file checked against another recording than the one it was made from
    if checked:
        result = check_calibration(session, {r: c.T_head_cam for r, c in cal.cameras.items()})
        unseen = [r for r in cal.cameras if not len(_residuals(result, r))]
        if unseen:
            raise CalibrationError(f"{session.recording}: no usable view of the board by {', '.join(unseen)} (a board "
                                   f"seen by the rig and that camera at one instant): nothing to check the "
                                   f"calibration against")
    out.mkdir(parents=True, exist_ok=True)
    roles = list(cal.cameras)
    figures = [("Residuals per view", _per_view(out, session, result, roles)),
               ("Residuals per camera", _histograms(out, session, result, roles)),
               ("Board and camera poses in the rig", _poses(out, session, cal, result))]
    figures += [(f"Corner coverage and residuals ×{RESIDUAL_GAIN}: {role}", _coverage(out, session, result, role, cal))
                for role in roles]
    rows = []
    for role, c in cal.cameras.items():
        res = _residuals(result, role)
        rms = float(np.sqrt(np.mean(np.sum(res ** 2, 1)))) if len(res) else float("nan")
        rows.append(f"<tr><td>{role}</td><td>{c.views_used}</td><td>{c.views_rejected}</td><td>{rms:.3f}</td>"
                    f"<td>{', '.join(f'{v:.4f}' for v in c.sigma_rotation_deg)}</td>"
                    f"<td>{', '.join(f'{v:.4f}' for v in c.sigma_translation_mm)}</td>"
                    f"<td>{c.crop.x}, {c.crop.y}, {c.crop.width}×{c.crop.height}</td></tr>")
    rejected = []
    for role in roles:
        cam = result.cameras.get(role)
        for k, why in sorted((cam.views_rejected if cam else {}).items()):
            rejected.append(f"<li>{role}, instant {k} ({session.instants[k]} ns): {html.escape(why)}</li>")
        n_out = sum(int((~o.inlier).sum()) for o in result.observations if o.camera == role)
        if n_out:
            rejected.append(f"<li>{role}: {n_out} corners rejected as outliers</li>")
    for k, why in sorted(result.instants_rejected.items()):
        rejected.append(f"<li>instant {k}: {html.escape(why)}</li>")
    made, here, note = "", "", ""
    if checked:  # which figures are the file's and which this recording's
        made, here = "<sup>*</sup>", "<sup>†</sup>"
        note = ("<p><sup>*</sup> from the session the calibration was made on (the file's own figures); "
                "<sup>†</sup> on this recording, under the file's poses: well above the file's own residuals, the "
                "calibration does not fit this session.</p>")
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>hmdtrack calibration report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}img{{max-width:100%}}</style></head><body>
<h1>Headset calibration report</h1>
<p>Recording <code>{html.escape(session.recording)}</code>, headset <code>{html.escape(cal.headset_id)}</code>,
method <b>{html.escape(cal.method or result.method)}</b>, {len(session.instants)} instants.</p>
{note}
<table><tr><th>camera</th><th>views used{made}</th><th>views rejected{made}</th><th>residual RMS (px){here}</th>
<th>σ rotation x, y, z (°){made}</th><th>σ translation x, y, z (mm){made}</th><th>crop x, y, w×h</th></tr>
{''.join(rows)}</table>
<h2>Rejected</h2><ul>{''.join(rejected) or '<li>nothing</li>'}</ul>
{''.join(f'<h2>{html.escape(t)}</h2><img src="{f}">' for t, f in figures)}
</body></html>
"""
    (out / "index.html").write_text(page, encoding="utf-8")
    return out / "index.html"


def _save(fig, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=90)
    plt.close(fig)
    return name


def _residuals(result, camera):
    r = [o.residual[o.inlier] for o in result.observations if o.camera == camera]
    return np.concatenate(r) if r else np.zeros((0, 2))


def _per_view(out, session, result, roles) -> str:
    fig, axes = plt.subplots(len(roles) + 1, 1, figsize=(10, 2.2 * (len(roles) + 1)), sharex=True, squeeze=False)
    for ax, cam in zip(axes[:, 0], [*roles, "rig"]):
        names = list(session.rig) if cam == "rig" else [cam]
        by_k: dict[int, list] = {}
        for o in result.observations:
            if o.camera in names and o.inlier.any():
                by_k.setdefault(o.instant, []).append(o.residual[o.inlier])
        ks = sorted(by_k)
        rms = [np.sqrt(np.mean(np.sum(np.concatenate(by_k[k]) ** 2, 1))) for k in ks]
        if ks:
            ax.bar(ks, rms, color="tab:blue", label="used")
        rej = result.cameras[cam].views_rejected if cam in result.cameras else {}
        if rej:  # a rejected view has no residual: marked on the axis, not drawn as a bar of some height
            ax.plot(sorted(rej), [0] * len(rej), "x", color="tab:red", clip_on=False, label="rejected (no residual)")
        ax.set_ylim(bottom=0)
        ax.set_ylabel(f"{cam}\nRMS (px)")
        if ks or rej:
            ax.legend(loc="best", fontsize=7)
    axes[-1, 0].set_xlabel("instant")
    return _save(fig, out, "residuals_per_view.png")


def _histograms(out, session, result, roles) -> str:
    cams = [*roles, *session.rig]
    fig, ax = plt.subplots(figsize=(8, 4))
    for cam in cams:
        res = _residuals(result, cam)
        if len(res):
            ax.hist(np.linalg.norm(res, axis=1), bins=40, range=(0, 2.0), histtype="step", label=cam)
    ax.set_xlabel("corner residual (px)")
    ax.set_ylabel("corners")
    ax.legend(fontsize=7)
    return _save(fig, out, "residual_histogram.png")


def _coverage(out, session, result, role, cal) -> str:
    model = session.headset[role]
    fig, ax = plt.subplots(figsize=(6, 6 * model.height / model.width))
    ax.set_xlim(0, model.width)
    ax.set_ylim(model.height, 0)
    ax.set_aspect("equal")
    for o in result.observations:
        if o.camera != role:
            continue
        ok = o.inlier
        ax.plot(o.pixels[ok, 0], o.pixels[ok, 1], ".", color="tab:green", ms=3)
        ax.plot(o.pixels[~ok, 0], o.pixels[~ok, 1], "x", color="tab:red", ms=5)
        end = o.pixels - RESIDUAL_GAIN * o.residual
        for p, q in zip(o.pixels[ok], end[ok]):
            ax.plot([p[0], q[0]], [p[1], q[1]], "-", color="tab:blue", lw=0.6)
    crop = cal.cameras[role].crop
    ax.add_patch(plt.Rectangle((crop.x, crop.y), crop.width, crop.height, fill=False, ec="tab:orange", lw=1.5))
    ax.set_title(f"{role}: corners (green), outliers (red), residuals (blue), crop (orange)", fontsize=8)
    return _save(fig, out, f"coverage_{role}.png")


def _frustum(ax, T, size, color, label=None):
    c = T[:3, 3]
    corners = [T[:3, :3] @ np.array([x * size, y * size, 1.5 * size]) + c
               for x, y in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    for p in corners:
        ax.plot(*zip(c, p), color=color, lw=0.8)
    ring = [*corners, corners[0]]
    ax.plot(*zip(*ring), color=color, lw=0.8, label=label)


def _poses(out, session, cal, result) -> str:
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for i, cam in enumerate(session.rig.values()):
        _frustum(ax, cam.T_rig_cam, 0.04, "tab:gray", "rig cameras" if i == 0 else None)
    w = session.board.corners.max(0) if session.board is not None else np.array([0.05, 0.04, 0])
    outline = np.array([[0, 0, 0], [w[0], 0, 0], [w[0], w[1], 0], [0, w[1], 0], [0, 0, 0]])
    for j, (_k, T) in enumerate(sorted(result.board_poses.items())):
        p = outline @ T[:3, :3].T + T[:3, 3]
        ax.plot(*p.T, color="tab:green", lw=0.5, alpha=0.6, label="board" if j == 0 else None)
    colors = {"mouth": "tab:red", "eye_left": "tab:blue", "eye_right": "tab:purple"}
    for role, c in cal.cameras.items():
        _frustum(ax, cal.T_rig_head @ c.T_head_cam, 0.006, colors.get(role, "k"), role)
    head = cal.T_rig_head[:3, 3]
    ax.scatter(*head, color="k", s=10, label="head origin")
    pts = np.array([cam.T_rig_cam[:3, 3] for cam in session.rig.values()] + [head])
    mid, span = pts.mean(0), max(np.ptp(pts, axis=0).max(), 0.1) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    return _save(fig, out, "poses_3d.png")


# SPDX-License-Identifier: Apache-2.0
"""`hmdtrack calibrate intrinsics | extrinsics | import-rig | report | render-synthetic`."""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

import numpy as np

from .errors import CalibrationError


def add_parser(sub) -> None:
    cal = sub.add_parser("calibrate", help="headset camera intrinsics and extrinsics (docs/calibration.md)")
    csub = cal.add_subparsers(dest="calibrate_command", required=True, metavar="STEP")

    intr = csub.add_parser("intrinsics", help="one camera's intrinsics and distortion from board views")
    src = intr.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", help="a glob of 8-bit images, e.g. 'views/*.png'")
    src.add_argument("--recording", type=Path, help="a recording; with --camera")
    intr.add_argument("--camera", help="the recording's camera: a role (mouth, eye_left, eye_right) or a folder (cam3)")
    intr.add_argument("--board", help="chessboard:COLSxROWS:SQUARE_M or charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT] "
                                      "(a simulated session's own board when left out)")
    intr.add_argument("--dist-model", default="radtan4", choices=("radtan4", "radtan5"),
                      help="k1 k2 p1 p2 (the recording format's), or with k3")
    intr.add_argument("--out", type=Path, help="write the result as JSON to this file")
    intr.add_argument("--json", action="store_true", help="one JSON object on stdout")
    intr.set_defaults(func=_guarded(_intrinsics))

    ext = csub.add_parser("extrinsics", help="T_head_cam of each headset camera, σ, residuals and crop boxes")
    ext.add_argument("--recording", type=Path, required=True, help="rig and headset cameras in one recording")
    ext.add_argument("--method", choices=("board", "landmarks"), default="board",
                     help="board: the headset cameras' views of the board the rig tracks (default); landmarks: "
                          "2D-3D correspondences of face points (needs --landmarks)")
    ext.add_argument("--rig", type=Path, help="rig calibration (hmdtrack-rig YAML or Kalibr camchain); "
                                              "default: the recording's rig cameras")
    ext.add_argument("--head-pose", type=Path, help="tracked head pose table; default: groundtruth/head_pose.csv")
    ext.add_argument("--intrinsics", action="append", default=[], metavar="ROLE=FILE",
                     help="a headset camera's intrinsics from `calibrate intrinsics --out` (once per camera); "
                          "default: sensor.yaml")
    ext.add_argument("--board", help="board spec (as for intrinsics)")
    ext.add_argument("--landmarks", type=Path, help="landmarks method: '#timestamp [ns],camera,u,v,x,y,z' CSV")
    ext.add_argument("--roi", action="append", default=[], metavar="ROLE:X,Y,Z,R",
                     help="region of interest of a camera's crop box, a sphere in the head frame (m; once per "
                          "camera; defaults in docs/calibration.md)")
    ext.add_argument("--out", type=Path, help="write the headset calibration file (YAML)")
    ext.add_argument("--poses-out", type=Path, help="write T_rig_cam per instant for each camera (CSV) here")
    ext.add_argument("--report", type=Path, help="also write the report (PNG + index.html) to this folder")
    ext.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ext.set_defaults(func=_guarded(_extrinsics))

    imp = csub.add_parser("import-rig", help="convert a Kalibr camchain into the hmdtrack-rig format")
    imp.add_argument("camchain", type=Path, help="Kalibr's camchain YAML of the rig cameras")
    imp.add_argument("--rename", action="append", default=[], metavar="KALIBR=FOLDER",
                     help="name a Kalibr camera after the recording's folder, e.g. cam0=cam3")
    imp.add_argument("--out", type=Path, required=True, help="the hmdtrack-rig YAML to write")
    imp.set_defaults(func=_guarded(_import_rig))

    rep = csub.add_parser("report", help="residuals, coverage and poses of a headset calibration on a recording")
    rep.add_argument("--recording", type=Path, required=True, help="rig and headset cameras in one recording")
    rep.add_argument("--calibration", type=Path, required=True, help="headset calibration file")
    rep.add_argument("--rig", type=Path, help="rig calibration (as for extrinsics); default: the recording's")
    rep.add_argument("--head-pose", type=Path, help="tracked head pose table; default: groundtruth/head_pose.csv")
    rep.add_argument("--board", help="board spec")
    rep.add_argument("--out", type=Path, required=True, help="report folder (index.html and PNGs)")
    rep.set_defaults(func=_guarded(_report))

    ren = csub.add_parser("render-synthetic", help="synthetic headset views from the rig images (§5.1)")
    ren.add_argument("--recording", type=Path, required=True, help="a face session with rig cameras")
    ren.add_argument("--calibration", type=Path, required=True, help="headset calibration file")
    ren.add_argument("--mesh", type=Path, help="tracked mesh folder (default: the recording's groundtruth/mesh)")
    ren.add_argument("--rig", type=Path, help="rig calibration (as for extrinsics); default: the recording's")
    ren.add_argument("--head-pose", type=Path, help="tracked head pose table; default: groundtruth/head_pose.csv")
    ren.add_argument("--out", type=Path, required=True, help="the synthetic recording to write")
    ren.add_argument("--overlay", type=Path, help="write edge overlays on the real frames (PNG) to this folder")
    ren.add_argument("--frames", type=int, default=0, help="at most this many instants (0: all)")
    ren.set_defaults(func=_guarded(_render_synthetic))


def _guarded(command):
    """Runs a subcommand; a CalibrationError (bad input, unsolvable data) is a message and exit status 1."""
    def run(args: argparse.Namespace) -> int:
        try:
            return command(args)
        except CalibrationError as e:
            print(f"hmdtrack calibrate {args.calibrate_command}: error: {e}", file=sys.stderr)
            return 1
    return run


def _board(spec: str | None):
    from .boards import Board

    return Board.parse(spec) if spec else None


def _intrinsics(args) -> int:
    import cv2

    from .boards import Board
    from .intrinsics import calibrate_intrinsics

    board = _board(args.board)
    views, size = {}, None
    if args.images:
        paths = sorted(glob.glob(args.images))
        if not paths:
            raise CalibrationError(f"--images {args.images!r}: no file matches")
        if board is None:
            raise CalibrationError("--images needs --board")
        if args.camera:
            raise CalibrationError("--camera picks a camera of a --recording; --images are one camera's already")
        for p in paths:
            image = cv2.imread(p, cv2.IMREAD_GRAYSCALE)
            if image is None:
                raise CalibrationError(f"{p}: not an image OpenCV can read")
            if size is not None and image.shape[::-1] != size:
                raise CalibrationError(f"{p}: {image.shape[1]}x{image.shape[0]}, the other images are "
                                       f"{size[0]}x{size[1]}")
            size = image.shape[::-1]
            views[p] = board.detect(image)
    else:
        import hmdtrack

        if not args.camera:
            raise CalibrationError("--recording needs --camera ROLE|FOLDER")
        reader = hmdtrack.RecordingReader(str(args.recording))
        cams = [i for i, c in enumerate(reader.cameras) if args.camera in (c.name, c.role)]
        if len(cams) != 1:
            raise CalibrationError(f"{args.recording}: camera {args.camera!r} names {len(cams)} cameras "
                                   f"({', '.join(f'{c.name} ({c.role})' for c in reader.cameras)})")
        cam = reader.cameras[cams[0]]
        board = board or Board.from_metadata(dict(reader.info.metadata), f"{args.recording}/hmdtrack.yaml")
        size = (cam.width, cam.height)
        for k in range(reader.frame_count(cams[0])):
            views[str(reader.image_path(cams[0], k))] = board.detect(reader.read_image(cams[0], k))
    result = calibrate_intrinsics(views, board, size, dist_model=args.dist_model)
    doc = result.as_json()
    if args.out:
        args.out.write_text(json.dumps(doc, indent=2) + "\n")
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"rms {result.rms:.3f} px over {len(result.views_used)} views ({len(result.views_rejected)} rejected)")
        print(f"fx {doc['fx']:.2f} ± {doc['sigma']['fx']:.2f}  fy {doc['fy']:.2f} ± {doc['sigma']['fy']:.2f}  "
              f"cx {doc['cx']:.2f} ± {doc['sigma']['cx']:.2f}  cy {doc['cy']:.2f} ± {doc['sigma']['cy']:.2f}")
        print("dist " + " ".join(f"{v:+.5f}" for v in doc["dist"]))
        for name, why in result.views_rejected.items():
            print(f"rejected {name}: {why}")
    return 0


def _intrinsics_files(items: list[str]):
    from .geometry import CameraModel

    out = {}
    for item in items:
        role, sep, path = item.partition("=")
        if not sep:
            raise CalibrationError(f"--intrinsics {item!r}: expected ROLE=FILE")
        try:
            doc = json.loads(Path(path).read_text())
            out[role] = CameraModel.from_intrinsics(doc["width"], doc["height"],
                                                    [doc["fx"], doc["fy"], doc["cx"], doc["cy"]], doc["dist"])
        except OSError as e:
            raise CalibrationError(f"{path}: cannot read ({e.strerror})") from None
        except (ValueError, KeyError, TypeError) as e:
            raise CalibrationError(f"{path}: not a `calibrate intrinsics` result ({e!r})") from None
    return out


def _rois(items: list[str]) -> dict:
    from .headset_file import DEFAULT_ROI

    rois = dict(DEFAULT_ROI)
    for item in items:
        role, _, values = item.partition(":")
        try:
            x, y, z, r = (float(v) for v in values.split(","))
        except ValueError:
            raise CalibrationError(f"--roi {item!r}: expected ROLE:X,Y,Z,R in metres") from None
        if role not in rois or r <= 0:
            raise CalibrationError(f"--roi {item!r}: role must be one of {', '.join(rois)}, radius positive")
        rois[role] = ((x, y, z), r)
    return rois


def _check_output(path: Path | None, option: str, folder: bool) -> None:
    """Refuses an output the command could not write, before it computes anything: a file where a folder goes or
    a folder where a file goes, or a place whose parent folder does not exist."""
    if path is None:
        return
    if folder:
        if path.exists() and not path.is_dir():
            raise CalibrationError(f"{option} {path}: a file, not a folder")
    elif path.is_dir():
        raise CalibrationError(f"{option} {path}: a folder, not a file")
    elif not path.parent.is_dir():
        raise CalibrationError(f"{option} {path}: no folder {path.parent}")


# A headset camera whose board residuals are this large, or that the calibration puts this far from its design
# pose (the headset's sensor.yaml T_BS), was fit to something other than the board as given: a wrong board size
# or rig frame, or another camera's lens. Well calibrated, the residuals are a fraction of a pixel and a headset
# slips by millimetres and a degree or two (docs/calibration.md).
IMPLAUSIBLE_RMS_PX = 5.0
IMPLAUSIBLE_OFFSET_MM = 30.0
IMPLAUSIBLE_OFFSET_DEG = 15.0


def _refuse_implausible(session, result) -> None:
    from .geometry import rotation_angle_deg

    problems = []
    for role, c in result.cameras.items():
        rms = c.residuals.get("rms")
        nominal = session.nominal[role]
        offset_mm = float(1e3 * np.linalg.norm(c.T_head_cam[:3, 3] - nominal[:3, 3]))
        offset_deg = rotation_angle_deg(c.T_head_cam[:3, :3], nominal[:3, :3])
        if rms is not None and rms > IMPLAUSIBLE_RMS_PX:
            problems.append(f"{role}: residual rms {rms:.1f} px (above {IMPLAUSIBLE_RMS_PX:g})")
        if offset_mm > IMPLAUSIBLE_OFFSET_MM or offset_deg > IMPLAUSIBLE_OFFSET_DEG:
            problems.append(f"{role}: {offset_mm:.1f} mm and {offset_deg:.1f}° from its design pose (sensor.yaml "
                            f"T_BS; above {IMPLAUSIBLE_OFFSET_MM:g} mm or {IMPLAUSIBLE_OFFSET_DEG:g}°)")
    if problems:
        first = ("the board (--board, its square and marker sizes), that the rig file's frame is the head poses' frame"
                 if result.method == "board" else
                 "the landmarks file (its cameras, pixels and head-frame points), that the head poses match it")
        raise CalibrationError("the calibration does not fit the recording, so nothing was written: "
                               + "; ".join(problems) + f". Check {first}, and the headset cameras' intrinsics "
                               "(--intrinsics)")


def _extrinsics(args) -> int:
    import hmdtrack

    from .extrinsics import calibrate_board, calibrate_landmarks, propagate, read_landmarks
    from .geometry import rotation_angle_deg
    from .headset_file import headset_calibration, write_headset_calibration
    from .session import load_session

    rois = _rois(args.roi)
    if args.method == "landmarks" and args.landmarks is None:
        raise CalibrationError("--method landmarks needs --landmarks FILE")
    # Every output's place is checked before any work, so that a refused one leaves nothing half-written.
    _check_output(args.out, "--out", folder=False)
    _check_output(args.poses_out, "--poses-out", folder=True)
    _check_output(args.report, "--report", folder=True)
    session = load_session(args.recording, board=_board(args.board), rig_file=args.rig, head_pose=args.head_pose,
                           intrinsics=_intrinsics_files(args.intrinsics), detect=args.method == "board",
                           progress=not args.json)
    if args.method == "board":
        result = calibrate_board(session)
    else:
        result = calibrate_landmarks(session, read_landmarks(args.landmarks))
    _refuse_implausible(session, result)
    cal = headset_calibration(session, result, rois)
    if args.poses_out:
        args.poses_out.mkdir(parents=True, exist_ok=True)
        cols = [f"T_rig_cam_{r}{c}" for r in range(4) for c in range(4)]
        for role, Ts in propagate(session, result).items():
            rows = [f"{t}," + ",".join(f"{v:.12g}" for v in T.ravel()) for t, T in zip(session.instants, Ts)]
            (args.poses_out / f"T_rig_{role}.csv").write_text("#timestamp [ns]," + ",".join(cols) + "\n" +
                                                              "\n".join(rows) + "\n")
    truth = {}
    reader = hmdtrack.RecordingReader(str(args.recording))
    if reader.has_groundtruth("T_head_cam.yaml"):
        for role, T in reader.read_transforms("T_head_cam").items():
            if role in result.cameras:
                est = result.cameras[role].T_head_cam
                T = np.array(T).reshape(4, 4)
                truth[role] = {"rotation_deg": rotation_angle_deg(est[:3, :3], T[:3, :3]),
                               "translation_mm": float(1e3 * np.linalg.norm(est[:3, 3] - T[:3, 3]))}
    doc = {"recording": str(args.recording), "method": result.method,
           "cameras": {role: {"T_head_cam": [float(v) for v in c.T_head_cam.ravel()],
                              "sigma_rotation_deg": [float(v) for v in c.sigma_rotation_deg],
                              "sigma_translation_mm": [float(v) for v in c.sigma_translation_mm],
                              "residual_px": c.residuals, "views_used": len(c.views_used),
                              "views_rejected": len(c.views_rejected), "crop": cal.cameras[role].crop.as_dict(),
                              **({"error_vs_groundtruth": truth[role]} if role in truth else {})}
                       for role, c in result.cameras.items()},
           "rig_residual_px": result.rig_residuals, "instants": len(session.instants),
           "instants_rejected": len(result.instants_rejected)}
    if args.report:
        from .report import write_report

        write_report(args.report, session, cal, result)
    if args.out:  # last: a refused report or poses leave no calibration behind
        write_headset_calibration(args.out, cal)
    if args.json:
        print(json.dumps(doc))
    else:
        for role, c in doc["cameras"].items():
            sr, st = c["sigma_rotation_deg"], c["sigma_translation_mm"]
            line = (f"{role}: {c['views_used']} views ({c['views_rejected']} rejected), residual rms "
                    f"{c['residual_px']['rms']:.3f} px, σ rotation {max(sr):.4f}°, σ translation {max(st):.4f} mm, "
                    f"crop {c['crop']['x']},{c['crop']['y']} {c['crop']['width']}x{c['crop']['height']}")
            if "error_vs_groundtruth" in c:
                e = c["error_vs_groundtruth"]
                line += f"; vs ground truth {e['rotation_deg']:.4f}° {e['translation_mm']:.4f} mm"
            print(line)
        if args.out:
            print(f"wrote {args.out}")
    return 0


def _import_rig(args) -> int:
    from .rigfile import RigCamera, load_rig, write_rig

    rig = load_rig(args.camchain)
    for item in args.rename:
        old, sep, new = item.partition("=")
        if not sep or old not in rig:
            raise CalibrationError(f"--rename {item!r}: expected KALIBR=FOLDER with KALIBR one of {', '.join(rig)}")
        cam = rig.pop(old)
        rig[new] = RigCamera(new, cam.model, cam.T_rig_cam)
    write_rig(args.out, rig)
    print(f"wrote {args.out} ({len(rig)} cameras)", file=sys.stderr)
    return 0


def _report(args) -> int:
    from .headset_file import read_headset_calibration
    from .report import write_report
    from .session import load_session

    cal = read_headset_calibration(args.calibration)
    session = load_session(args.recording, board=_board(args.board), rig_file=args.rig, head_pose=args.head_pose,
                           progress=True)
    write_report(args.out, session, cal, None)
    print(f"wrote {args.out / 'index.html'}", file=sys.stderr)
    return 0


def _render_synthetic(args) -> int:
    from .synthetic import render_synthetic

    render_synthetic(args)
    return 0

# SPDX-License-Identifier: Apache-2.0
"""The calibration tool (issue 6) against sessions with known truth: accuracy at 0.3 px corner noise,
reported σ against the spread of repeated calibrations, outliers, degenerate and corrupt inputs, the
files it reads and writes, and the command line end to end on the bundled calibration session."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import hmdtrack
import numpy as np
import pytest

pytest.importorskip("scipy")

from calibration_sessions import BOARD, model_of, observe, simulated_session  # noqa: E402
from conftest import FIXTURES  # noqa: E402
from hmdtrack_calibration import CalibrationError  # noqa: E402
from hmdtrack_calibration.boards import Board, Detection  # noqa: E402
from hmdtrack_calibration.extrinsics import calibrate_board, calibrate_landmarks, read_landmarks  # noqa: E402
from hmdtrack_calibration.geometry import exp_so3, inv, log_so3, make_T  # noqa: E402
from hmdtrack_calibration.headset_file import (  # noqa: E402
    Crop,
    HeadsetCalibration,
    HeadsetCamera,
    crop_box,
    read_headset_calibration,
    write_headset_calibration,
)
from hmdtrack_calibration.intrinsics import calibrate_intrinsics  # noqa: E402
from hmdtrack_calibration.rigfile import load_rig, rig_from_recording, write_rig  # noqa: E402

SIM_CALIBRATION = FIXTURES / "sim-calibration"


def errors(T_est, T_true):
    """Rotation error vector (°, about the head frame's axes) and translation error (mm)."""
    return np.degrees(log_so3(T_est[:3, :3] @ T_true[:3, :3].T)), 1e3 * (T_est[:3, 3] - T_true[:3, 3])


# ---- the board method -----------------------------------------------------------------------------

def test_board_method_meets_the_accuracy_targets():
    # 30 s of a board session at 6 Hz, corners with 0.3 px noise: every headset camera within 0.05° and
    # 0.3 mm of the truth (issue 6). Measured: at most 0.017° and 0.008 mm.
    session, truth, _ = simulated_session(seed=0, instants=180, noise_px=0.3)
    result = calibrate_board(session)
    assert set(result.cameras) == set(truth)
    for role, cam in result.cameras.items():
        rot, trans = errors(cam.T_head_cam, truth[role])
        assert np.linalg.norm(rot) <= 0.05, role
        assert np.linalg.norm(trans) <= 0.3, role
        # 0.3 px per coordinate: corner residuals of about 0.3 · √2 px.
        assert 0.3 < cam.residuals["rms"] < 0.5, role


def test_reported_sigma_matches_the_spread_of_repeated_calibrations():
    # Monte Carlo: the same session with 16 noise draws. The reported σ (per axis of rotation and
    # translation) must be within a factor 2 of the observed standard deviation; with 16 draws the
    # sample deviation itself is uncertain by about ±18 %. Measured ratios: 0.73-1.56.
    draws = [simulated_session(seed=1, instants=48, noise_px=0.3, noise_seed=i) for i in range(16)]
    errs, sigmas = {}, {}
    for session, truth, _ in draws:
        for role, cam in calibrate_board(session).cameras.items():
            rot, trans = errors(cam.T_head_cam, truth[role])
            errs.setdefault(role, []).append(np.r_[rot, trans])
            sigmas.setdefault(role, []).append(np.r_[cam.sigma_rotation_deg, cam.sigma_translation_mm])
    for role in errs:
        observed = np.std(errs[role], axis=0, ddof=1)
        reported = np.mean(sigmas[role], axis=0)
        ratio = reported / observed
        assert np.all((ratio > 0.5) & (ratio < 2.0)), (role, ratio)


def test_outlying_corners_and_views_are_rejected():
    session, truth, _ = simulated_session(seed=2, instants=60, noise_px=0.3)
    rng = np.random.default_rng(0)
    # Misdetected corners: 5 % of the eye_left corners 4-8 px off.
    for k in range(60):
        d = session.detections[("eye_left", k)]
        if len(d):
            bad = rng.random(len(d)) < 0.05
            px = d.pixels.copy()
            px[bad] += rng.choice([-1, 1], (bad.sum(), 2)) * rng.uniform(4, 8, (bad.sum(), 2))
            session.detections[("eye_left", k)] = Detection(d.ids, px)
    # A whole mouth view of a board 1 cm and 10° away from where the rig saw it (a frame mixed up in time).
    seen = [k for k in range(60) if len(session.detections[("mouth", k)]) >= 6]
    k_bad = seen[len(seen) // 2]
    session.detections[("mouth", k_bad)] = _moved_view(session, truth, k_bad, rng)
    result = calibrate_board(session)
    assert result.cameras["eye_left"].residuals["rejected"] > 0
    assert k_bad in result.cameras["mouth"].views_rejected
    for role, cam in result.cameras.items():
        rot, trans = errors(cam.T_head_cam, truth[role])
        assert np.linalg.norm(rot) <= 0.1 and np.linalg.norm(trans) <= 0.3, role


def _moved_view(session, truth, k, rng):
    """What the mouth camera would see of a board 1 cm and 10° away from where the rig saw it."""
    _, _, T_rig_board = simulated_session(seed=2, instants=60, noise_px=0.3)
    T_wrong = T_rig_board[k] @ make_T(exp_so3([0.17, 0, 0]), [0.01, 0, 0])
    T_cam_board = inv(truth["mouth"]) @ inv(session.T_rig_head[k]) @ T_wrong
    return observe(session.headset["mouth"], T_cam_board, 0.3, rng)


def test_a_camera_that_never_sees_the_board_is_named():
    session, _, _ = simulated_session(seed=0, instants=24)
    for k in range(24):
        session.detections[("eye_right", k)] = Detection(np.zeros(0, int), np.zeros((0, 2)))
    with pytest.raises(CalibrationError, match="eye_right.*never sees the board"):
        calibrate_board(session)


def test_a_session_the_rig_never_sees_is_an_error():
    session, _, _ = simulated_session(seed=0, instants=12)
    for key in list(session.detections):
        if key[0].startswith("cam"):
            session.detections[key] = Detection(np.zeros(0, int), np.zeros((0, 2)))
    with pytest.raises(CalibrationError, match="no rig camera saw the board"):
        calibrate_board(session)


# ---- the landmarks method ----------------------------------------------------------------------------

def _landmarks_csv(path, session, truth, role, n=60, noise_px=0.5, outliers=0.2, seed=0):
    """Tracked-mesh vertices (rig frame) in front of a headset camera at two instants, their pixels with
    noise, and a fraction of wrong correspondences."""
    rng = np.random.default_rng(seed)
    model = session.headset[role]
    T = truth[role]
    rows = ["#timestamp [ns],camera,u,v,x,y,z"]
    for k in (0, len(session.instants) // 2):
        # Points 2-5 cm in front of the camera, inside its view: the face surface it looks at.
        d = rng.uniform(0.02, 0.05, n)
        xy = rng.uniform(-0.6, 0.6, (n, 2)) * d[:, None]
        p_cam = np.c_[xy, d]
        p_head = p_cam @ T[:3, :3].T + T[:3, 3]
        p_rig = p_head @ session.T_rig_head[k][:3, :3].T + session.T_rig_head[k][:3, 3]
        px = model.project(inv(T), p_head) + rng.normal(0, noise_px, (n, 2))
        bad = rng.random(n) < outliers
        px[bad] = rng.uniform(0, model.width, (bad.sum(), 2))
        for (u, v), (x, y, z) in zip(px, p_rig):
            rows.append(f"{session.instants[k]},{role},{u},{v},{x},{y},{z}")
    path.write_text("\n".join(rows) + "\n")
    return path


def test_landmarks_method_recovers_the_pose_despite_wrong_correspondences(tmp_path):
    session, truth, _ = simulated_session(seed=3, instants=12)
    marks = []
    for i, role in enumerate(truth):
        marks += read_landmarks(_landmarks_csv(tmp_path / f"{role}.csv", session, truth, role, seed=i))
    result = calibrate_landmarks(session, marks)
    for role, cam in result.cameras.items():
        rot, trans = errors(cam.T_head_cam, truth[role])
        # 120 points at 0.5 px: reported σ ≈ 0.1°, 0.06 mm per axis; measured errors ≤ 0.14°, 0.10 mm.
        assert np.linalg.norm(rot) <= 0.2 and np.linalg.norm(trans) <= 0.3, role
        assert cam.residuals["rejected"] >= 15
        assert np.all(cam.sigma_rotation_deg < 0.2)


@pytest.mark.parametrize("text, match", [
    ("", "expected the header"),
    ("#timestamp [ns],camera,u,v,x,y,z\n1,mouth,1,2,3\n", "expected 7 fields"),
    ("#timestamp [ns],camera,u,v,x,y,z\nten,mouth,1,2,3,4,5\n", "integer timestamp"),
    ("#timestamp [ns],camera,u,v,x,y,z\n1,mouth,nan,2,3,4,5\n", "finite"),
    ("#timestamp [ns],camera,u,v,x,y,z\n", "no landmarks"),
])
def test_landmark_files_are_validated(tmp_path, text, match):
    p = tmp_path / "lm.csv"
    p.write_text(text)
    with pytest.raises(CalibrationError, match=match):
        read_landmarks(p)


# ---- intrinsics -------------------------------------------------------------------------------------

def _views(model, n, rng, tilt_deg=30.0, noise_px=0.3):
    views = {}
    for i in range(n):
        R = exp_so3(np.radians(tilt_deg) * rng.uniform(-1, 1, 3) * [1, 1, 0.3])
        centre = np.array([0.0315, 0.0245, 0.0])
        T = make_T(R, [0, 0, 0.05] - R @ centre)
        views[f"v{i}"] = observe(model, T, noise_px, rng)
    return views


def test_intrinsics_recover_a_known_camera():
    from hmdtrack_models.sim.cameras import headset_cameras

    model = model_of(headset_cameras(400, 400)["mouth"])
    result = calibrate_intrinsics(_views(model, 20, np.random.default_rng(0)), BOARD, (400, 400))
    for got, want, s in zip(result.K[[0, 1, 0, 1], [0, 1, 2, 2]], model.K[[0, 1, 0, 1], [0, 1, 2, 2]],
                            [result.sigma[k] for k in ("fx", "fy", "cx", "cy")]):
        assert abs(got - want) <= max(4 * s, 1e-3)
    assert np.allclose(result.dist[:2], model.dist[:2], atol=0.01)
    assert 0.2 < result.rms < 0.5 and len(result.views_used) == 20


def test_intrinsics_reject_a_bad_view():
    from hmdtrack_models.sim.cameras import headset_cameras

    model = model_of(headset_cameras(400, 400)["mouth"])
    views = _views(model, 12, np.random.default_rng(1))
    d = views["v3"]
    views["v3"] = Detection(d.ids, d.pixels + np.random.default_rng(2).normal(0, 4, d.pixels.shape))
    result = calibrate_intrinsics(views, BOARD, (400, 400))
    assert "v3" in result.views_rejected and result.rms < 0.5


def test_intrinsics_refuse_too_few_and_parallel_views():
    from hmdtrack_models.sim.cameras import headset_cameras

    model = model_of(headset_cameras(400, 400)["mouth"])
    with pytest.raises(CalibrationError, match="too few views"):
        calibrate_intrinsics(_views(model, 3, np.random.default_rng(0)), BOARD, (400, 400))
    with pytest.raises(CalibrationError, match="degenerate views"):
        calibrate_intrinsics(_views(model, 10, np.random.default_rng(0), tilt_deg=0.0), BOARD, (400, 400))


def test_intrinsics_from_rendered_board_images():
    """Detection and calibration together, on images of the simulator's board renderer."""
    from hmdtrack_models.sim.cameras import Camera, headset_cameras
    from hmdtrack_models.sim.rig import BoardRenderer, BoardSpec

    cam = headset_cameras(320, 320)["mouth"]
    cam = Camera(cam.name, cam.width, cam.height, cam.K, cam.dist, np.eye(4))
    renderer = BoardRenderer(cam, BoardSpec(), ir=True)
    rng = np.random.default_rng(5)
    views = {}
    for i in range(14):
        R = exp_so3(np.radians(30) * rng.uniform(-1, 1, 3) * [1, 1, 0.3])
        T = make_T(R, [0, 0, 0.045] - R @ np.array([0.0315, 0.0245, 0.0]))
        image = np.clip(renderer.render(T, rng), 0, 255).astype(np.uint8)
        views[f"v{i}"] = BOARD.detect(image)
    result = calibrate_intrinsics(views, BOARD, (320, 320))
    # Rendered and detected (blur, noise, mip-mapped texture): within 1 % in focal length, 1.5 px in
    # the principal point.
    assert abs(result.K[0, 0] / cam.K[0, 0] - 1) < 0.01 and abs(result.K[1, 1] / cam.K[1, 1] - 1) < 0.01
    assert np.abs(result.K[:2, 2] - cam.K[:2, 2]).max() < 1.5
    assert result.rms < 0.6


# ---- files -------------------------------------------------------------------------------------------

def test_board_specs():
    assert str(Board.parse("chessboard:9x6:0.025")) == "chessboard:9x6:0.025"
    assert Board.parse("charuco:9x7:0.007:0.00525").dictionary == "DICT_4X4_50"
    assert Board.parse("chessboard:4x3:0.01").corners.shape == (12, 3)
    for bad in ("chess:9x6:0.02", "chessboard:9:0.02", "charuco:9x7:0.007:0.008", "charuco:9x7:0.007:0.005:NOPE",
                "chessboard:1x6:0.02", "chessboard:9x6:-1"):
        with pytest.raises(CalibrationError, match="--board"):
            Board.parse(bad)


def test_rig_file_round_trip_and_kalibr_import(tmp_path):
    session, _, _ = simulated_session(seed=0, instants=2)
    write_rig(tmp_path / "rig.yaml", session.rig)
    back = load_rig(tmp_path / "rig.yaml")
    assert set(back) == set(session.rig)
    for name, cam in session.rig.items():
        np.testing.assert_allclose(back[name].T_rig_cam, cam.T_rig_cam, atol=1e-12)
        np.testing.assert_allclose(back[name].model.K, cam.model.K)
    # The same rig as a Kalibr camchain: cam0 is the reference, T_cn_cnm1 chains neighbours.
    names = list(session.rig)
    T = [session.rig[n].T_rig_cam for n in names]
    lines = []
    for i, n in enumerate(names):
        m = session.rig[n].model
        lines += [f"cam{i}:", "  camera_model: pinhole", f"  intrinsics: {m.intrinsics}",
                  "  distortion_model: radtan", f"  distortion_coeffs: {list(map(float, m.dist))}",
                  f"  resolution: [{m.width}, {m.height}]", f"  rostopic: /{n}/image_raw"]
        if i:
            rel = inv(T[i]) @ T[i - 1]  # T_cn_cnm1 maps points from camera n-1 to camera n
            lines.append("  T_cn_cnm1:")
            lines += [f"  - {list(map(float, row))}" for row in rel]
    (tmp_path / "camchain.yaml").write_text("\n".join(lines) + "\n")
    kalibr = load_rig(tmp_path / "camchain.yaml")
    for i in range(len(names)):
        np.testing.assert_allclose(kalibr[f"cam{i}"].T_rig_cam, inv(T[0]) @ T[i], atol=1e-9)


@pytest.mark.parametrize("text, match", [
    ("format: [unclosed", "not valid YAML"),
    ("42", "expected a mapping"),
    ("format: hmdtrack-rig\nversion: 2\ncameras: {}\n", "version: expected 1"),
    ("format: hmdtrack-rig\nversion: 1\ncameras: {}\n", "at least one camera"),
    ("format: hmdtrack-rig\nversion: 1\ncameras:\n  cam3: {resolution: [8, 8]}\n", "missing field 'intrinsics'"),
    ("format: hmdtrack-rig\nversion: 1\ncameras:\n  cam3: {resolution: [8, 8], intrinsics: [1, 1, 4]}\n",
     "cam3.intrinsics: expected a list of 4"),
    ("format: hmdtrack-rig\nversion: 1\ncameras:\n  cam3: {resolution: [8, 8], intrinsics: [1, 1, 4, 4]}\n",
     "missing field 'T_rig_cam'"),
    ("format: hmdtrack-rig\nversion: 1\ncameras:\n  cam3: {resolution: [8, 8], intrinsics: [1, 1, 4, 4], "
     "T_rig_cam: [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}\n", "not a rigid transform"),
    ("format: hmdtrack-rig\nversion: 1\ncameras:\n  cam3: {resolution: [8, 8], intrinsics: [-1, 1, 4, 4], "
     "T_rig_cam: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}\n", "focal lengths must be positive"),
    ("cam0: {resolution: [8, 8], intrinsics: [1, 1, 4, 4]}\ncam2: {resolution: [8, 8], intrinsics: [1, 1, 4, 4]}\n",
     "skips cam1"),
    ("something: else\n", "neither"),
])
def test_corrupt_rig_files_are_named(tmp_path, text, match):
    p = tmp_path / "rig.yaml"
    p.write_text(text)
    with pytest.raises(CalibrationError, match=match) as e:
        load_rig(p)
    assert str(p) in str(e.value)


def test_headset_calibration_file_round_trip_and_validation(tmp_path, monkeypatch):
    session, truth, _ = simulated_session(seed=0, instants=2)
    cams = {r: HeadsetCamera(r, session.headset[r], truth[r], Crop(10, 12, 100, 100), np.array([0.01, 0.02, 0.03]),
                             np.array([0.1, 0.2, 0.3]), {"rms": 0.4, "observations": 10}, 5, 1) for r in truth}
    cal = HeadsetCalibration(cams, session.T_rig_head[0], "sim", "board")
    write_headset_calibration(tmp_path / "h.yaml", cal)
    back = read_headset_calibration(tmp_path / "h.yaml")
    for r in truth:
        np.testing.assert_allclose(back.cameras[r].T_head_cam, truth[r], atol=1e-12)
        assert back.cameras[r].crop == Crop(10, 12, 100, 100)
        np.testing.assert_allclose(back.cameras[r].sigma_translation_mm, [0.1, 0.2, 0.3])
    text = (tmp_path / "h.yaml").read_text()
    # Written beside its place and renamed: a write that fails half-way (a full disk) leaves the file as it was,
    # and no partial file.
    real_write = pathlib.Path.write_text

    def half_then_full(self, data, *args, **kwargs):
        real_write(self, data[:len(data) // 2], *args, **kwargs)
        raise OSError(28, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(pathlib.Path, "write_text", half_then_full)
        with pytest.raises(OSError, match="No space left"):
            write_headset_calibration(tmp_path / "h.yaml", cal)
    assert (tmp_path / "h.yaml").read_text() == text and sorted(p.name for p in tmp_path.iterdir()) == ["h.yaml"]
    for old, new, match in [("x: 10", "x: 150", "does not lie inside"), ("flip: none", "flip: sideways", "flip"),
                            ("format: hmdtrack-headset-calibration", "format: other", "format"),
                            ("  mouth:", "  nose:", "not a headset camera role")]:
        p = tmp_path / "bad.yaml"
        p.write_text(text.replace(old, new, 1))
        with pytest.raises(CalibrationError, match=match):
            read_headset_calibration(p)


def test_crop_box_covers_the_region_of_interest():
    session, truth, _ = simulated_session(seed=0, instants=2)
    model = session.headset["eye_left"]
    crop = crop_box(model, truth["eye_left"], (0.032, 0.0, 0.004), 0.019)
    assert crop.width == crop.height and crop.x >= 0 and crop.x + crop.width <= model.width
    centre = model.project(inv(truth["eye_left"]), np.array([[0.032, 0.0, 0.004]]))[0]
    assert crop.x < centre[0] < crop.x + crop.width and crop.y < centre[1] < crop.y + crop.height
    # A region larger than the view is clipped to the image.
    big = crop_box(model, truth["eye_left"], (0.032, 0.0, 0.004), 0.2)
    assert big.width <= model.width and big.height <= model.height


# ---- the command line on the bundled session --------------------------------------------------------

def test_extrinsics_cli_on_the_bundled_session(tmp_path):
    out = tmp_path / "headset.yaml"
    proc = subprocess.run([sys.executable, "-m", "hmdtrack", "calibrate", "extrinsics", "--recording",
                           str(SIM_CALIBRATION), "--out", str(out), "--report", str(tmp_path / "report"),
                           "--poses-out", str(tmp_path / "poses"), "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert set(doc["cameras"]) == {"mouth", "eye_left", "eye_right"}
    for role, c in doc["cameras"].items():
        # Corners found in rendered images (blur, noise, a strongly distorting lens) carry a detector
        # bias that 3-4 views per camera do not average out: measured 0.14-0.26° and 0.08-0.16 mm.
        assert c["error_vs_groundtruth"]["rotation_deg"] < 0.5, role
        assert c["error_vs_groundtruth"]["translation_mm"] < 0.5, role
        assert {"rms", "median", "p95", "max", "observations", "rejected"} <= set(c["residual_px"])
        assert c["views_used"] >= 3
    cal = read_headset_calibration(out)
    assert set(cal.cameras) == {"mouth", "eye_left", "eye_right"}
    report = tmp_path / "report"
    assert (report / "index.html").exists()
    for name in ("residuals_per_view.png", "residual_histogram.png", "poses_3d.png", "coverage_mouth.png"):
        assert (report / name).stat().st_size > 5000, name
    poses = (tmp_path / "poses" / "T_rig_mouth.csv").read_text().splitlines()
    assert len(poses) == 13 and poses[0].startswith("#timestamp [ns],T_rig_cam_00")
    # `calibrate report` checks a calibration file against a recording on its own.
    proc = subprocess.run([sys.executable, "-m", "hmdtrack", "calibrate", "report", "--recording",
                           str(SIM_CALIBRATION), "--calibration", str(out), "--out", str(tmp_path / "r2")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    page = (tmp_path / "r2" / "index.html").read_text()
    assert "mouth" in page and "from the session the calibration was made on" in page
    # Against a recording where no camera sees the board, there is nothing to report: refused, nothing written.
    from hmdtrack_calibration.report import write_report
    from hmdtrack_calibration.session import load_session

    blind = load_session(SIM_CALIBRATION)
    blind.detections.clear()  # the board found in no image, as in a session without one
    with pytest.raises(CalibrationError, match="no usable view of the board by mouth, eye_left, eye_right"):
        write_report(tmp_path / "r3", blind, cal, None)
    assert not (tmp_path / "r3").exists()


def test_cli_errors_name_the_problem(tmp_path):
    bad = tmp_path / "rig.yaml"
    bad.write_text("format: hmdtrack-rig\nversion: 1\ncameras: {}\n")
    proc = subprocess.run([sys.executable, "-m", "hmdtrack", "calibrate", "extrinsics", "--recording",
                           str(SIM_CALIBRATION), "--rig", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 1 and "rig.yaml: cameras" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "hmdtrack", "calibrate", "intrinsics", "--images",
                           str(tmp_path / "none*.png"), "--board", "chessboard:9x6:0.02"], capture_output=True,
                          text=True)
    assert proc.returncode == 1 and "no file matches" in proc.stderr
    image = tmp_path / "board.png"
    __import__("cv2").imwrite(str(image), np.zeros((8, 8), np.uint8))
    proc = subprocess.run([sys.executable, "-m", "hmdtrack", "calibrate", "intrinsics", "--images", str(image),
                           "--board", "chessboard:9x6:0.02", "--camera", "mouth"], capture_output=True, text=True)
    assert proc.returncode == 1 and "--camera picks a camera of a --recording" in proc.stderr, proc.stderr


def calibrate(*args):
    return subprocess.run([sys.executable, "-m", "hmdtrack", "calibrate", *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def test_extrinsics_refuses_inputs_that_do_not_fit_the_session_and_writes_nothing(tmp_path):
    """A misnamed camera, intrinsics of another resolution, a rig file naming a headset camera, an output that
    cannot be written: refused before any work. A board of the wrong size: the fit is refused (its residuals and
    the poses far from the design), and no file is written."""
    out = tmp_path / "headset.yaml"
    base = ("extrinsics", "--recording", SIM_CALIBRATION, "--out", out)
    intrinsics = tmp_path / "mouth.json"
    intrinsics.write_text(json.dumps({"width": 400, "height": 400, "fx": 200, "fy": 200, "cx": 199.5, "cy": 199.5,
                                      "dist": [0, 0, 0, 0]}))
    proc = calibrate(*base, "--intrinsics", f"mouht={intrinsics}")
    assert proc.returncode == 1 and "--intrinsics mouht: not a headset camera of" in proc.stderr, proc.stderr
    proc = calibrate(*base, "--intrinsics", f"mouth={intrinsics}")
    assert proc.returncode == 1 and "--intrinsics mouth: calibrated at 400x400, the recording's mouth camera" in \
        proc.stderr, proc.stderr
    reader = hmdtrack.RecordingReader(str(SIM_CALIBRATION))
    rig = rig_from_recording(reader)
    mouth_folder = next(c.name for c in reader.cameras if c.role == "mouth")
    first = next(iter(rig.values()))
    write_rig(tmp_path / "rig.yaml", {**rig, mouth_folder: type(first)(mouth_folder, first.model, first.T_rig_cam)})
    proc = calibrate(*base, "--rig", tmp_path / "rig.yaml")
    assert proc.returncode == 1 and f"rig cameras ['{mouth_folder}'] are headset cameras" in proc.stderr, proc.stderr
    (tmp_path / "taken").write_text("a file")
    proc = calibrate(*base, "--poses-out", tmp_path / "taken")
    assert proc.returncode == 1 and "--poses-out" in proc.stderr and "a file, not a folder" in proc.stderr
    proc = calibrate(*base[:-1], tmp_path / "no" / "headset.yaml")
    assert proc.returncode == 1 and f"no folder {tmp_path / 'no'}" in proc.stderr
    proc = calibrate(*base, "--board", "charuco:9x7:0.0075:0.00525")  # squares of 7.5 mm where they are 7
    assert proc.returncode == 1 and "the calibration does not fit the recording, so nothing was written" in \
        proc.stderr, proc.stderr
    assert "from its design pose" in proc.stderr or "residual rms" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mouth.json", "rig.yaml", "taken"]  # nothing written


def test_render_synthetic_and_the_yaml_reader_name_their_problem(tmp_path):
    proc = calibrate("render-synthetic", "--recording", SIM_CALIBRATION, "--calibration", tmp_path / "none.yaml",
                     "--out", tmp_path / "s", "--frames", "-1")
    assert proc.returncode == 1 and "--frames must be 0 (every instant) or more, got -1" in proc.stderr
    cut = tmp_path / "cut.yaml"
    cut.write_text("format: hmdtrack-headset-calibration\nversion: 1\ncameras:\n  mouth: {resolution: [200, 200\n")
    with pytest.raises(CalibrationError, match=r"cut.yaml:5: not valid YAML"):
        read_headset_calibration(cut)


# ---- synthetic headset views from the rig ------------------------------------------------------------

def test_render_synthetic_reproduces_the_simulators_synthetic_view(tmp_path):
    """A face session with a rig (its rig images are the synthetic domain's light) and the true
    calibration: the views rendered from the rig through the tracked mesh against the simulator's own
    synthetic headset frames of the same instants (same seed: same expressions, slip, head pose)."""
    import hmdtrack
    from hmdtrack_models.sim.session import SessionConfig, simulate

    common = {"frames": 2, "seed": 7, "identity": 2, "width": 128, "height": 128, "progress": False, "workers": 1}
    face = simulate(SessionConfig(out=tmp_path / "face", domain="real", rig=6, rig_width=640, rig_height=480,
                                  **common))
    own = simulate(SessionConfig(out=tmp_path / "own", domain="synthetic", **common))
    reader = hmdtrack.RecordingReader(str(face))
    truth = reader.read_transforms("T_head_cam")
    from hmdtrack_calibration.geometry import CameraModel

    cams = {c.role: HeadsetCamera(c.role, CameraModel.from_intrinsics(c.width, c.height, c.intrinsics, c.distortion),
                                  np.array(truth[c.role]).reshape(4, 4), Crop(0, 0, c.width, c.height))
            for c in reader.cameras if c.role in hmdtrack.ROLES}
    _, _, heads = reader.read_groundtruth("head_pose")
    write_headset_calibration(tmp_path / "cal.yaml", HeadsetCalibration(cams, heads[0].reshape(4, 4), "sim", "truth"))
    proc = subprocess.run([sys.executable, "-m", "hmdtrack", "calibrate", "render-synthetic", "--recording", str(face),
                           "--calibration", str(tmp_path / "cal.yaml"), "--out", str(tmp_path / "rendered"),
                           "--overlay", str(tmp_path / "overlay")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rendered = hmdtrack.RecordingReader(str(tmp_path / "rendered"))
    assert rendered.info.domain == "synthetic" and rendered.has_groundtruth("z.csv")
    simulated = hmdtrack.RecordingReader(str(own))
    # Each camera's exposure is its own (auto-exposure per camera), so intensities are compared after
    # one gain fit per image. Measured: correlation 0.87 (mouth), 0.60-0.65 (eyes: a mesh from the rig
    # cannot hold the lid shell and the eyeball seen through the opening at once); median difference
    # 5.6-9.4 DN of 255 (mean 8.0-12.6), measured with these settings.
    floor = {"mouth": 0.8, "eye_left": 0.5, "eye_right": 0.5}
    for i, cam in enumerate(rendered.cameras):
        j = simulated.camera_for_role(cam.role)
        for k in range(rendered.frame_count(i)):
            x, y = rendered.read_image(i, k).astype(float), simulated.read_image(j, k).astype(float)
            valid = x > 0
            assert valid.mean() > 0.3, cam.role
            gain = (x[valid] @ y[valid]) / (x[valid] @ x[valid])
            assert np.corrcoef(x[valid], y[valid])[0, 1] > floor[cam.role], cam.role
            assert np.median(np.abs(gain * x[valid] - y[valid])) < 15, cam.role
    assert len(list((tmp_path / "overlay").glob("*.png"))) == 6
    # A mesh that fails half-way leaves nothing at --out (the recording is made beside it and renamed once whole).
    import shutil

    broken = tmp_path / "face-broken"
    shutil.copytree(face, broken)
    meshes = sorted((broken / "groundtruth" / "mesh").glob("*.ply"))
    meshes[-1].write_bytes(meshes[-1].read_bytes()[:200])
    proc = calibrate("render-synthetic", "--recording", broken, "--calibration", tmp_path / "cal.yaml", "--out",
                     tmp_path / "rendered-broken")
    assert proc.returncode == 1 and meshes[-1].name in proc.stderr, proc.stderr
    assert not (tmp_path / "rendered-broken").exists() and not (tmp_path / "rendered-broken.partial").exists()
    assert not list(tmp_path.glob(".rendered-broken.partial-*"))  # its build folder is gone too
    proc = calibrate("render-synthetic", "--recording", face, "--calibration", tmp_path / "cal.yaml", "--out",
                     tmp_path / "rendered")
    assert proc.returncode == 1 and "rendered: already exists; refusing to overwrite it" in proc.stderr


def test_ply_meshes_round_trip_and_refuse_bad_files(tmp_path):
    from hmdtrack import Error
    from hmdtrack.mesh import Mesh, read_ply, write_ply

    mesh = Mesh(np.random.default_rng(0).normal(size=(5, 3)), np.array([[0, 1, 2], [2, 3, 4]]))
    write_ply(tmp_path / "m.ply", mesh)
    back = read_ply(tmp_path / "m.ply")
    np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=1e-6)
    assert back.faces.tolist() == mesh.faces.tolist()
    data = (tmp_path / "m.ply").read_bytes()
    header_end = data.index(b"end_header\n") + len(b"end_header\n")
    cases = {
        "truncated": data[:-3],
        "no header": b"PK\x03\x04" + data,
        "ascii": data.replace(b"binary_little_endian", b"ascii"),
        "count lies": data.replace(b"element vertex 5", b"element vertex 9"),
        "huge count": data.replace(b"element face 2", b"element face 99999999999"),
        "out of range": (data[:header_end + 60] + b"\x03" + np.array([0, 1, 9], "<u4").tobytes()
                         + data[header_end + 73:]),
        "quad": data[:header_end + 60] + b"\x04" + data[header_end + 61:],
        "nan": data[:header_end] + np.float32("nan").tobytes() + data[header_end + 4:],
    }
    for name, blob in cases.items():
        (tmp_path / "bad.ply").write_bytes(blob)
        with pytest.raises(Error, match="bad.ply"):
            read_ply(tmp_path / "bad.ply")
        print(name, "refused")

# SPDX-License-Identifier: Apache-2.0
"""The headset simulator: determinism, ground truth consistency, the modality gap, artifacts, read-back."""

from __future__ import annotations

import filecmp
import subprocess
import sys

import cv2
import hmdtrack
import numpy as np
import pytest
from hmdtrack_models.sim import avatar, cameras, expression, identity, render
from hmdtrack_models.sim.session import ROLES, T0_NS, SessionConfig, simulate

SIZE = 96


def small(tmp_path, name, **kw) -> SessionConfig:
    args = {"out": tmp_path / name, "frames": 12, "width": SIZE, "height": SIZE, "workers": 1, "progress": False}
    args.update(kw)
    return SessionConfig(**args)


def all_files(root):
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


def test_same_arguments_give_bit_identical_output_whatever_the_worker_count(tmp_path):
    a = simulate(small(tmp_path, "a", seed=5, workers=1))
    b = simulate(small(tmp_path, "b", seed=5, workers=2))
    files = all_files(a)
    assert files == all_files(b) and len(files) > 3 * 12
    _, mismatch, errors = filecmp.cmpfiles(a, b, [str(f) for f in files], shallow=False)
    assert mismatch == [] and errors == []
    c = simulate(small(tmp_path, "c", seed=6))
    assert (a / "groundtruth" / "z.csv").read_bytes() != (c / "groundtruth" / "z.csv").read_bytes()


def test_every_output_reads_back_through_the_recording_reader(tmp_path):
    root = simulate(small(tmp_path, "r", domain="synthetic", seed=3))
    r = hmdtrack.RecordingReader(str(root))
    assert r.info.domain == "synthetic"
    assert r.info.metadata["seed"] == "3" and r.info.metadata["simulator_version"]
    assert sorted(r.info.groundtruth) == ["T_head_cam.yaml", "expression.csv", "z.csv"]
    assert [c.role for c in r.cameras] == list(ROLES)
    for c in range(3):
        for i in range(r.frame_count(c)):
            img = r.read_image(c, i)
            assert img.shape == (SIZE, SIZE) and img.dtype == np.uint8
    cols, ts, z = r.read_groundtruth("z")
    assert cols == [f"z{k}" for k in range(256)] and z.shape == (12, 256)
    names, ts2, s = r.read_groundtruth("expression")
    assert names == list(expression.NAMES) and len(names) >= 12
    np.testing.assert_array_equal(ts, ts2)
    # z in the file is the avatar map of the expression in the file.
    np.testing.assert_allclose(z, avatar.AvatarCode()(s), rtol=1e-12, atol=1e-12)
    T = r.read_transforms("T_head_cam")
    assert set(T) == set(ROLES)


def test_synthetic_and_clean_timestamps_are_exact(tmp_path):
    for config in (small(tmp_path, "syn", domain="synthetic"), small(tmp_path, "clean", domain="real", clean=True)):
        r = hmdtrack.RecordingReader(str(simulate(config)))
        period = round(1e9 / 90)
        for c in range(3):
            np.testing.assert_array_equal(r.timestamps(c), T0_NS + np.rint(np.arange(12) * 1e9 / 90).astype(np.int64))
            assert abs(np.diff(r.timestamps(c)).mean() - period) < 1


def test_real_domain_artifacts(tmp_path):
    r = hmdtrack.RecordingReader(str(simulate(small(tmp_path, "art", frames=400, width=32, height=32, seed=9,
                                                        drop_rate=0.05))))
    nominal = T0_NS + np.rint(np.arange(400) * 1e9 / 90).astype(np.int64)
    period = 1e9 / 90
    offsets = {}
    for c, role in enumerate(ROLES):
        t = r.timestamps(c)
        # Drops are gaps in data.csv (about 5 % of 400), never black frames.
        assert 5 < 400 - len(t) < 40
        assert np.diff(t).max() > 1.5 * period
        index = np.rint((t - T0_NS) / period).astype(int)
        offsets[role] = t - nominal[index]
        assert offsets[role].std() > 50_000  # jitter of ~0.15 ms
        assert min(r.read_image(c, i).max() for i in range(0, len(t), 50)) > 0
    assert abs(offsets["eye_right"].mean() - offsets["mouth"].mean() - 800_000) < 60_000  # phase offset
    assert abs(offsets["eye_left"].mean() - offsets["mouth"].mean()) < 60_000


def test_slip_is_recorded_and_bounded(tmp_path):
    for seed in range(4):
        r = hmdtrack.RecordingReader(str(simulate(small(tmp_path, f"slip{seed}", frames=1, width=16, height=16,
                                                        seed=seed))))
        T = r.read_transforms("T_head_cam")
        moved = []
        for cam in r.cameras:
            nominal = np.array(cam.T_BS).reshape(4, 4)
            true = np.array(T[cam.role]).reshape(4, 4)
            delta = np.linalg.inv(nominal) @ true
            angle = np.degrees(np.arccos(np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1, 1)))
            assert angle <= 1.0 + 1e-9
            moved.append(np.linalg.norm(true[:3, 3] - nominal[:3, 3]))
        # Rotation is about the headset's centre, so a camera moves by at most 2 mm + 1° x its lever arm.
        assert 0 < max(moved) < 2e-3 + np.radians(1.0) * 0.06
        assert float(r.info.metadata["slip_translation_mm"]) <= 2.0


def pupil_centroid(labels):
    ys, xs = np.nonzero(labels == render.PUPIL)
    return np.array([xs.mean(), ys.mean()]), len(xs)


@pytest.mark.parametrize("role,side", [("eye_left", 1.0), ("eye_right", -1.0)])
def test_projected_pupil_centre_lands_on_the_rendered_pupil(role, side):
    idt = identity.draw_identity(2)
    cams = cameras.apply_slip(cameras.headset_cameras(240, 240, idt.ipd),
                              cameras.draw_slip(np.random.default_rng(1), 2.0, 1.0))
    renderer = render.CameraRenderer(cams[role], idt, "real", side)
    rng = np.random.default_rng(0)
    checked = 0
    for yaw in (-0.6, 0.0, 0.5):
        for pitch in (-0.3, 0.0, 0.4):
            s = np.zeros(len(expression.NAMES))
            s[expression.INDEX["gaze_yaw"]], s[expression.INDEX["gaze_pitch"]] = yaw, pitch
            image, labels = renderer.render(s, rng)
            centroid, area = pupil_centroid(labels)
            eye = render.Eye(idt, side, s)
            projected = cams[role].project(eye.pupil_centre[None])[0]
            assert area > 20
            assert np.linalg.norm(centroid - projected) < 1.0, (yaw, pitch)
            # And the pupil is dark in the IR image (dark-pupil illumination).
            pupil = labels == render.PUPIL
            iris = labels == render.IRIS
            assert image[pupil].mean() < 0.5 * image[iris].mean()
            checked += 1
    assert checked == 9


def test_modality_gap_with_shared_geometry():
    """Same face, same expression, same camera: identical geometry (materials), different appearance."""
    idt = identity.draw_identity(1)
    cams = cameras.headset_cameras(128, 128, idt.ipd)
    s = expression.sample_trajectory(30, 90, np.random.default_rng(4))[20]
    s[expression.INDEX["blink_left"]] = s[expression.INDEX["blink_right"]] = 0.0
    for role, side in (("mouth", None), ("eye_left", 1.0)):
        real = render.CameraRenderer(cams[role], idt, "real", side)
        syn = render.CameraRenderer(cams[role], idt, "synthetic", side)
        img_r, lab_r = real.render(s, np.random.default_rng(0))
        img_s, lab_s = syn.render(s, np.random.default_rng(0))
        np.testing.assert_array_equal(lab_r, lab_s)
        face = lab_r != render.BACKGROUND
        # Intensity distributions over the face differ clearly (two-sample KS statistic).
        a, b = np.sort(img_r[face]), np.sort(img_s[face])
        grid = np.linspace(min(a[0], b[0]), max(a[-1], b[-1]), 512)
        ks = np.abs(np.searchsorted(a, grid) / len(a) - np.searchsorted(b, grid) / len(b)).max()
        assert ks > 0.25, role
        # The IR LEDs fall off with distance: real images are far less uniform than the rig's lighting.
        assert img_r[face].std() / img_r[face].mean() > 1.3 * img_s[face].std() / img_s[face].mean(), role


def test_headset_light_lights_a_synthetic_view_as_the_real_one_is_lit():
    """--headset-light: the same geometry and the synthetic albedo, shaded by the headset's LEDs. Its
    light's pattern over the face is the real view's, not the rig's (the log ratio to the real image,
    whose albedo differs by a near-constant factor, is flat), and it changes nothing but the light."""
    idt = identity.draw_identity(1)
    cam = cameras.headset_cameras(96, 96, idt.ipd)["mouth"]
    s = expression.sample_trajectory(30, 90, np.random.default_rng(4))[20]
    real = render.CameraRenderer(cam, idt, "real", None)
    rig = render.CameraRenderer(cam, idt, "synthetic", None)
    lit = render.CameraRenderer(cam, idt, "synthetic", None, headset_light=True)
    (img_r, lab_r), (img_s, lab_s), (img_l, lab_l) = (r._render_linear(s) for r in (real, rig, lit))
    np.testing.assert_array_equal(lab_l, lab_s)
    np.testing.assert_array_equal(lab_l, lab_r)
    skin = (lab_r == render.SKIN) & (img_r > 1) & (img_s > 1) & (img_l > 1)
    spread = lambda a, b: np.log(a[skin] / b[skin]).std()  # noqa: E731
    assert spread(img_l, img_r) < 0.5 * spread(img_s, img_r)
    # The synthetic albedo is kept: lips against skin as in the rig's rendering, not as in IR.
    lip = lab_r == render.LIP
    ratio = lambda img: np.median(img[lip]) / np.median(img[lab_r == render.SKIN])  # noqa: E731
    assert abs(ratio(img_l) / ratio(img_r) - 1) > 0.05


def test_headset_light_changes_only_the_cameras_named(tmp_path):
    plain = simulate(small(tmp_path, "plain", domain="synthetic", frames=3))
    lit = simulate(small(tmp_path, "lit", domain="synthetic", frames=3, headset_light=("mouth",)))
    for c, role in enumerate(ROLES):
        same = filecmp.dircmp(plain / "mav0" / f"cam{c}" / "data", lit / "mav0" / f"cam{c}" / "data")
        assert (not same.diff_files) == (role != "mouth"), role
    assert hmdtrack.RecordingReader(str(lit)).info.metadata["headset_light"] == "mouth"
    assert "headset_light" not in hmdtrack.RecordingReader(str(plain)).info.metadata
    for bad, message in (({"domain": "real"}, "is for the synthetic domain"), ({"headset_light": ("nose",)},
                                                                               "unknown cameras")):
        config = small(tmp_path, "bad", **{"domain": "synthetic", "headset_light": ("mouth",), **bad})
        with pytest.raises(ValueError, match=message):
            config.validate()


def test_glints_only_in_the_real_domain():
    idt = identity.draw_identity(0)
    cam = cameras.headset_cameras(200, 200, idt.ipd)["eye_left"]
    s = np.zeros(len(expression.NAMES))
    real, _ = render.CameraRenderer(cam, idt, "real", 1.0).render(s, np.random.default_rng(0))
    syn, labels = render.CameraRenderer(cam, idt, "synthetic", 1.0).render(s, np.random.default_rng(0))
    eye = np.isin(labels, (render.IRIS, render.PUPIL, render.SCLERA))
    assert (real[eye] > 255).sum() >= 1      # a saturated corneal reflection of an LED
    assert np.percentile(real[eye], 99.9) > 1.5 * np.percentile(real[eye], 95)
    assert not (syn[eye] > 255).any()


def test_trajectories_share_a_distribution_but_are_unpaired():
    # 15 minutes each: long enough that slow processes (vergence, 2 s timescale) average out.
    a = expression.sample_trajectory(80_000, 90, np.random.default_rng(1))
    b = expression.sample_trajectory(80_000, 90, np.random.default_rng(2))
    for k, name in enumerate(expression.NAMES):
        low, high = expression.PARAMETERS[name]
        assert a[:, k].min() >= low and a[:, k].max() <= high, name
        span = high - low
        assert abs(a[:, k].mean() - b[:, k].mean()) < 0.1 * span, name
    jaw = expression.INDEX["jaw_open"]
    assert abs(np.corrcoef(a[:, jaw], b[:, jaw])[0, 1]) < 0.1  # unpaired
    assert a[:, jaw].std() > 0.05  # and it moves
    blinks = np.sum(np.diff((a[:, expression.INDEX["blink_left"]] > 0.5).astype(int)) == 1)
    assert 150 < blinks < 600  # ~17/min over 15 min
    # Smooth: frame-to-frame steps are small next to each parameter's spread (saccades and blinks aside).
    # Syllabic jaw motion at ~5 Hz sampled at 90 Hz has mean |step| / std = 4·√2·5/90 ≈ 0.31.
    for name, bound in (("jaw_open", 0.4), ("smile_left", 0.1), ("brow_raise", 0.1)):
        k = expression.INDEX[name]
        assert np.abs(np.diff(a[:, k])).mean() < bound * a[:, k].std() + 1e-9, name
        assert np.abs(np.diff(a[:, k], 2)).max() < 0.2, name  # no jumps (a step of 1 would show as ~1)


def test_low_frame_rates_sample_the_same_process():
    # At 2 Hz the syllabic jaw band (3-7 Hz) lies above Nyquist: simulated at 2 Hz the jaw never moved.
    low = expression.sample_trajectory(400, 2, np.random.default_rng(5))
    fine = expression.sample_trajectory(399 * 45 + 1, 90, np.random.default_rng(5))
    np.testing.assert_array_equal(low, fine[::45])
    assert low[:, expression.INDEX["jaw_open"]].std() > 0.05
    # A rate that does not divide 90 Hz is simulated at the next whole multiple above it (7 · 14 Hz).
    odd = expression.sample_trajectory(50, 14, np.random.default_rng(6))
    np.testing.assert_array_equal(odd, expression.sample_trajectory(49 * 7 + 1, 98, np.random.default_rng(6))[::7])


def test_avatar_code_is_fixed_and_smooth():
    s = expression.sample_trajectory(500, 90, np.random.default_rng(3))
    z1, z2 = avatar.AvatarCode()(s), avatar.AvatarCode()(s)
    np.testing.assert_array_equal(z1, z2)
    assert z1.shape == (500, 256)
    assert np.abs(np.diff(z1, axis=0)).mean() < 0.2 * z1.std()
    assert np.linalg.matrix_rank(z1 - z1.mean(0), tol=1e-6) >= 12  # z carries the whole state


def test_cli_and_bad_arguments(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "hmdtrack", "simulate", *a], capture_output=True,  # noqa: E731
                                    text=True, timeout=300)
    p = run("--out", str(tmp_path / "x"), "--frames", "3", "--size", "32x24", "--quiet")
    assert p.returncode == 0, p.stderr
    assert p.stderr == "" and p.stdout == ""  # --quiet: nothing but errors (a script's logs stay its own)
    assert hmdtrack.RecordingReader(str(tmp_path / "x")).cameras[0].width == 32
    p = run("--out", str(tmp_path / "u"), "--frames", "1", "--size", "32x24")
    assert p.returncode == 0 and p.stderr.endswith(f"wrote {tmp_path / 'u'}\n"), p.stderr
    assert run("--out", str(tmp_path / "y"), "--size", "big").returncode == 2
    assert "--frames must be at least 1" in run("--out", str(tmp_path / "z"), "--frames", "0").stderr
    p = run("--out", str(tmp_path / "w"), "--calibration-board")
    assert p.returncode == 2 and "needs capture-rig cameras" in p.stderr
    p = run("--out", str(tmp_path / "v"), "--headset-light", "mouth")  # the real domain
    assert p.returncode == 2 and "--headset-light is for the synthetic domain" in p.stderr
    p = run("--out", str(tmp_path / "x"), "--frames", "2", "--quiet")  # exists already
    assert p.returncode == 1 and "already holds a recording" in p.stderr


def test_distortion_model_round_trip():
    cam = cameras.headset_cameras(120, 100)["mouth"]
    origin, d = cam.rays()
    # Points along each pixel's ray project back onto that pixel.
    pts = origin + 0.05 * d.reshape(-1, 3)
    px = cam.project(pts).reshape(100, 120, 2)
    u, v = np.meshgrid(np.arange(120), np.arange(100))
    err = np.hypot(px[..., 0] - u, px[..., 1] - v)
    assert err.max() < 1e-3


def test_images_look_like_the_figure(tmp_path):
    """A smoke check that rendering produces a face: most of an eye image is face, not background."""
    root = simulate(small(tmp_path, "look", frames=1, width=64, height=64, clean=True))
    r = hmdtrack.RecordingReader(str(root))
    img = r.read_image(1, 0)
    assert (img > 20).mean() > 0.35  # the top of an eye camera's view is the dark headset beyond the brow
    assert cv2.Laplacian(img.astype(np.float32), cv2.CV_32F).std() > 1.0


def test_bad_sessions_are_refused_before_anything_is_written(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    for bad, message in (({"identity": -1}, r"--identity must be 0 or more, got -1"),
                         ({"rig": 2, "rig_width": 0, "rig_height": 0}, r"--rig-size must be within 16x16"),
                         ({"rig": 2, "rig_width": 8, "rig_height": 8}, r"--rig-size must be within 16x16"),
                         ({"workers": -1}, r"--workers must be 0 \(one per CPU\) or more"),
                         ({"out": tmp_path / "file"}, r"is a file, not a folder")):
        config = small(tmp_path, "bad", **bad)
        with pytest.raises(ValueError, match=message):
            simulate(config)
    assert not (tmp_path / "bad").exists()

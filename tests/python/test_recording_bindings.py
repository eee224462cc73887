# SPDX-License-Identifier: Apache-2.0
"""The recording reader and writer from Python (the C++ tests cover each validation error in depth)."""

from __future__ import annotations

import hmdtrack
import numpy as np
import pytest


def make_camera(role, w=6, h=4, fmt="gray8"):
    cam = hmdtrack.CameraInfo()
    cam.role = role
    cam.width, cam.height = w, h
    cam.pixel_format = fmt
    cam.rate_hz = 90.0
    return cam


def test_round_trip_through_python(tmp_path):
    info = hmdtrack.RecordingInfo()
    info.domain = "synthetic"
    info.metadata = {"seed": "5"}
    rng = np.random.default_rng(0)
    frames = {role: [rng.integers(0, 256, (4, 6), dtype=np.uint8) for _ in range(3)] for role in hmdtrack.ROLES}
    with hmdtrack.RecordingWriter(str(tmp_path / "r"), info) as w:
        for c, role in enumerate(hmdtrack.ROLES):
            assert w.add_camera(make_camera(role)) == c
            for i, img in enumerate(frames[role]):
                w.write_frame(c, 1000 + 10 * i, img)
        w.write_groundtruth("z", ["a", "b"], np.array([1000, 1010], np.int64), np.array([[1.5, 2.0], [-3.0, 0.25]]))
    r = hmdtrack.RecordingReader(str(tmp_path / "r"))
    assert r.info.domain == "synthetic" and r.info.metadata == {"seed": "5"}
    assert [c.role for c in r.cameras] == list(hmdtrack.ROLES)
    for c, role in enumerate(hmdtrack.ROLES):
        np.testing.assert_array_equal(r.timestamps(c), [1000, 1010, 1020])
        for i, img in enumerate(frames[role]):
            np.testing.assert_array_equal(r.read_image(c, i), img)
    cols, ts, values = r.read_groundtruth("z")
    assert cols == ["a", "b"]
    np.testing.assert_array_equal(ts, [1000, 1010])
    np.testing.assert_array_equal(values, [[1.5, 2.0], [-3.0, 0.25]])


def test_sensor_yaml_numbers_are_floats_to_a_yaml_1_1_reader(tmp_path):
    # PyYAML (Kalibr's reader of sensor.yaml) takes 4e-04 for a string; the writer's 4.0e-04 is a float to it.
    yaml = pytest.importorskip("yaml")
    cam = make_camera("mouth")
    cam.intrinsics = [48.0, 48.0, 47.5, 47.5]
    cam.distortion = [-0.22, 0.06, 4e-4, -3e-4, 1e21]
    with hmdtrack.RecordingWriter(str(tmp_path / "r"), hmdtrack.RecordingInfo()) as w:
        w.add_camera(cam)
        w.write_frame(0, 1000, np.zeros((4, 6), np.uint8))
    doc = yaml.safe_load((tmp_path / "r" / "mav0" / "cam0" / "sensor.yaml").read_text())
    assert doc["distortion_coefficients"] == [-0.22, 0.06, 4e-4, -3e-4, 1e21]
    assert all(isinstance(v, float) for v in doc["distortion_coefficients"])
    assert hmdtrack.RecordingReader(str(tmp_path / "r")).cameras[0].distortion == [-0.22, 0.06, 4e-4, -3e-4, 1e21]


def test_gray16_and_strided_arrays(tmp_path):
    with hmdtrack.RecordingWriter(str(tmp_path / "r"), hmdtrack.RecordingInfo()) as w:
        w.add_camera(make_camera("mouth", fmt="gray16"))
        big = np.arange(8 * 6, dtype=np.uint16).reshape(8, 6) * 1000
        w.write_frame(0, 1, big[::2])  # every other row: a strided view, written without a copy
    back = hmdtrack.RecordingReader(str(tmp_path / "r")).read_image(0, 0)
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, big[::2])


def test_writer_errors(tmp_path):
    with hmdtrack.RecordingWriter(str(tmp_path / "r"), hmdtrack.RecordingInfo()) as w:
        w.add_camera(make_camera("mouth"))
        with pytest.raises(hmdtrack.Error, match="expected 6x4 gray8"):
            w.write_frame(0, 1, np.zeros((5, 6), np.uint8))
        with pytest.raises(hmdtrack.Error, match="uint8"):
            w.write_frame(0, 1, np.zeros((4, 6), np.float32))
        with pytest.raises(ValueError, match="unknown camera role 'nose'"):
            make_camera("nose")


def test_a_with_block_left_by_an_exception_abandons_the_recording(tmp_path):
    # Ctrl-C half-way through `hmdtrack simulate`
    with pytest.raises(KeyboardInterrupt), hmdtrack.RecordingWriter(str(tmp_path / "r"), hmdtrack.RecordingInfo()) as w:
        w.add_camera(make_camera("mouth"))
        w.write_frame(0, 1, np.zeros((4, 6), np.uint8))
        raise KeyboardInterrupt
    assert (tmp_path / "r" / "mav0").is_dir() and not (tmp_path / "r" / "hmdtrack.yaml").exists()
    with pytest.raises(ValueError, match="hmdtrack.yaml"):
        hmdtrack.RecordingReader(str(tmp_path / "r"))
    w = hmdtrack.RecordingWriter(str(tmp_path / "s"), hmdtrack.RecordingInfo())
    w.abandon()
    w.close()  # does nothing once abandoned
    assert not (tmp_path / "s" / "hmdtrack.yaml").exists()


def test_reader_error_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="not a folder"):
        hmdtrack.RecordingReader(str(tmp_path / "missing"))

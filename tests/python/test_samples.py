# SPDX-License-Identifier: Apache-2.0
"""samples/python: what an integrator copies runs, and tracks as the replay Tracker does (samples/cpp:
test_installed_sdk.py); the streaming sample's OSC is the replay Tracker's z, the calibration sample's file the
command line's and near the ground truth."""

from __future__ import annotations

import importlib.util
import io
import socket
import subprocess
import sys
import threading
import time

import hmdtrack
import numpy as np
import pytest
from conftest import REPO
from test_oak import _frame, _tracker_and_queues


def test_pushed_camera_frames_track_as_the_replay_tracker(real_recording, default_model):
    expected = list(hmdtrack.Tracker(str(real_recording), str(default_model)))
    hold_end = hmdtrack.RecordingReader(str(real_recording)).neutral_hold_end
    # The recording's hold as the sample's timed hold: from its first headset frame to the hold's end.
    hold_s = (hold_end - expected[0].timestamp) / 1e9
    run = subprocess.run([sys.executable, str(REPO / "samples" / "python" / "push_camera.py"), "--model",
                          str(default_model), "--recording", str(real_recording), "--neutral-hold", repr(hold_s)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    rows = [line.split() for line in run.stdout.splitlines()]
    assert [int(r[0]) for r in rows] == [e.timestamp for e in expected]
    assert [r[1] == "1" for r in rows] == [e.timestamp < hold_end for e in expected]
    np.testing.assert_allclose(np.array([[float(v) for v in r[2:]] for r in rows]), np.stack([e.z for e in expected]),
                               atol=1e-6)
    assert run.stderr.startswith("hold a neutral face for") and "neutral hold done" in run.stderr
    assert "headset frames out: 52" in run.stderr
    # Without --neutral-hold it takes the recording's own hold: the same frames held, the same z.
    plain = subprocess.run([sys.executable, str(REPO / "samples" / "python" / "push_camera.py"), "--model",
                            str(default_model), "--recording", str(real_recording)],
                           capture_output=True, text=True, timeout=120)
    assert plain.returncode == 0, plain.stderr
    assert plain.stdout == run.stdout


def _sample(name):
    spec = importlib.util.spec_from_file_location(name, REPO / "samples" / "python" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_oak_sample_streams_z_from_depthai_queues(real_recording, default_model):
    reader = hmdtrack.RecordingReader(str(real_recording))
    expected = list(hmdtrack.Tracker(str(real_recording), str(default_model)))
    tracker, queues = _tracker_and_queues(reader, default_model)
    frames = sorted((int(t), role, k) for role in hmdtrack.ROLES
                    for k, t in enumerate(reader.timestamps(reader.camera_for_role(role))))

    def device():  # every frame of the three cameras in capture order, then the device goes away
        for n, (t, role, k) in enumerate(frames):
            queues[role].send(_frame(reader.read_image(reader.camera_for_role(role), k), t, sequence=k))
            # Paced as cameras are: each frame is in before the next is captured (three threads racing through a
            # recording would reach the synchronizer frames apart, which it drops and counts).
            while tracker.stats["frames_in"] <= n:
                time.sleep(0.0005)
        for q in queues.values():
            q.close()

    # The sample's timed hold (main's --neutral-hold): the recording's, from its first headset frame.
    tracker.hold_neutral_for((reader.neutral_hold_end - expected[0].timestamp // 1000 * 1000) / 1e9)
    out = io.StringIO()
    cameras = threading.Thread(target=device)
    cameras.start()
    stats = _sample("oak_capture").stream(tracker, queues, out)
    cameras.join()
    rows = [line.split() for line in out.getvalue().splitlines()]
    assert stats["frames_in"] == len(frames) and stats["results"] == len(expected) == len(rows)
    assert [int(r[0]) for r in rows] == [e.timestamp // 1000 * 1000 for e in expected]  # depthai's microseconds
    assert [r[1] == "1" for r in rows] == [e.neutral_hold for e in expected]
    np.testing.assert_allclose(np.array([[float(v) for v in r[2:]] for r in rows]), np.stack([e.z for e in expected]),
                               atol=1e-6)


def test_the_oak_sample_says_when_there_is_no_device(default_model):
    from hmdtrack.oak import devices

    if devices():
        pytest.skip("an OAK is attached")
    run = subprocess.run([sys.executable, str(REPO / "samples" / "python" / "oak_capture.py"), "--model",
                          str(default_model), "--camera", "mouth=CAM_A", "eye_left=CAM_B", "eye_right=CAM_C"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "oak_capture: no OAK device found" in run.stderr, run.stderr


def _osc_receiver():
    """A python-osc server on a free local port (an independent decoder of the OSC the sample sends)."""
    dispatcher_mod = pytest.importorskip("pythonosc.dispatcher")
    from pythonosc import osc_server

    received = {"/hmdtrack/z": [], "/hmdtrack/status": []}
    dispatcher = dispatcher_mod.Dispatcher()
    for address, messages in received.items():
        dispatcher.map(address, lambda _addr, *args, messages=messages: messages.append(args))
    server = osc_server.ThreadingOSCUDPServer(("127.0.0.1", 0), dispatcher)
    server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)  # the whole unpaced burst
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, received


def test_the_streaming_sample_sends_the_replay_trackers_z_by_osc(real_recording, default_model):
    expected = list(hmdtrack.Tracker(str(real_recording), str(default_model)))
    server, received = _osc_receiver()
    try:
        run = subprocess.run([sys.executable, str(REPO / "samples" / "python" / "stream_z.py"), "--model",
                              str(default_model), "--to", f"127.0.0.1:{server.server_address[1]}", "--recording",
                              str(real_recording), "--as-fast-as-possible"],
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        for _ in range(100):  # the last datagrams may still be on their way to the server's thread
            if len(received["/hmdtrack/z"]) >= len(expected):
                break
            time.sleep(0.05)
    finally:
        server.shutdown()
    assert f"done: {len(expected)} headset frames sent" in run.stderr
    z = {args[0]: args[1:] for args in received["/hmdtrack/z"]}
    assert sorted(z) == [e.timestamp for e in expected]
    for e in expected:  # float32 on the wire: the replay Tracker's z to float32's precision
        np.testing.assert_allclose(np.array(z[e.timestamp]), e.z, rtol=1e-6, atol=1e-6)
    assert len(received["/hmdtrack/status"]) == len(expected)
    assert all(valid == 1 for _t, _confidence, valid, _latency in received["/hmdtrack/status"])


def test_the_streaming_sample_refuses_what_it_cannot_open(default_model):
    for args, says in ((["--camera", "mouth=/dev/hmdtrack-no-such-camera"], "no such camera"),
                       (["--camera", "mouth"], "--camera expects ROLE=DEVICE"),
                       (["--recording", "/nonexistent"], "/nonexistent")):
        run = subprocess.run([sys.executable, str(REPO / "samples" / "python" / "stream_z.py"), "--model",
                              str(default_model), "--to", "127.0.0.1:9", *args],
                             capture_output=True, text=True, timeout=60)
        assert run.returncode == 1 and says in run.stderr, run.stderr
    run = subprocess.run([sys.executable, str(REPO / "samples" / "python" / "stream_z.py"), "--model",
                          str(default_model), "--to", "localhost", "--recording", "/nonexistent"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 1 and "--to expects HOST:PORT, got 'localhost'" in run.stderr, run.stderr


def _calibrate_sample(*args):
    return subprocess.run([sys.executable, str(REPO / "samples" / "python" / "calibrate_headset.py"), *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def _pose_errors(calibration, recording):
    """Each camera's rotation (°) and translation (mm) error of the file as the SDK reads it, against the truth."""
    from hmdtrack_calibration.geometry import rotation_angle_deg

    read = hmdtrack.HeadsetCalibration.load(str(calibration))
    truth = hmdtrack.RecordingReader(str(recording)).read_transforms("T_head_cam")
    errors = {}
    for role, values in read.T_head_cam.items():
        T, T_true = np.array(values).reshape(4, 4), np.array(truth[role]).reshape(4, 4)
        errors[role] = (rotation_angle_deg(T[:3, :3], T_true[:3, :3]), 1e3 * np.linalg.norm(T[:3, 3] - T_true[:3, 3]))
    return errors


def test_the_calibration_sample_writes_the_file_the_sdk_reads(tmp_path):
    session = REPO / "tests" / "fixtures" / "sim-calibration"
    run = _calibrate_sample("--session", session, "--out", tmp_path / "headset.yaml")
    assert run.returncode == 0, run.stderr
    assert len(run.stdout.splitlines()) == 3 and "against the ground truth" in run.stdout
    # The command line's computation (`hmdtrack calibrate extrinsics`), to the byte.
    cli = subprocess.run([sys.executable, "-m", "hmdtrack", "calibrate", "extrinsics", "--recording", str(session),
                          "--out", str(tmp_path / "cli.yaml"), "--json"], capture_output=True, text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr
    assert (tmp_path / "headset.yaml").read_bytes() == (tmp_path / "cli.yaml").read_bytes()
    for role, (rotation_deg, translation_mm) in _pose_errors(tmp_path / "headset.yaml", session).items():
        # The bound of test_calibration.py's test of the same session (measured 0.21-0.29° and 0.12-0.16 mm).
        assert rotation_deg < 0.5 and translation_mm < 0.5, role
    assert set(hmdtrack.HeadsetCalibration.load(str(tmp_path / "headset.yaml")).crops) == set(hmdtrack.ROLES)


def test_the_calibration_sample_takes_the_lenses_from_a_board_session(tmp_path):
    board = tmp_path / "board"
    made = subprocess.run([sys.executable, "-m", "hmdtrack", "simulate", "--out", str(board), "--calibration-board",
                           "--rig", "2", "--rig-size", "640x480", "--size", "200x200", "--frames", "90", "--fps", "6",
                           "--seed", "102", "--quiet"], capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    session = REPO / "tests" / "fixtures" / "sim-calibration"
    run = _calibrate_sample("--session", session, "--board-session", board, "--out", tmp_path / "headset.yaml")
    assert run.returncode == 0, run.stderr
    assert run.stderr.count(" lens: rms ") == 3
    # The lenses calibrated from the board's views instead of given: the poses as close to the truth within twice
    # the bound with the true lenses (a lens fit to tens of views leaves a bias the pose absorbs).
    for role, (rotation_deg, translation_mm) in _pose_errors(tmp_path / "headset.yaml", session).items():
        assert rotation_deg < 1.0 and translation_mm < 1.0, role


def test_the_calibration_sample_names_what_it_cannot_use(tmp_path):
    run = _calibrate_sample("--session", REPO / "tests" / "fixtures" / "sim-real", "--out", tmp_path / "h.yaml")
    assert run.returncode == 1 and run.stderr.startswith("calibrate_headset: "), run.stderr
    assert "does not describe a ChArUco board" in run.stderr and not (tmp_path / "h.yaml").exists()
    run = _calibrate_sample("--session", REPO / "tests" / "fixtures" / "sim-real", "--board", "charuco:7x5:0.009:0.007",
                            "--out", tmp_path / "h.yaml")
    assert run.returncode == 1 and "no rig cameras" in run.stderr, run.stderr
    run = _calibrate_sample("--session", REPO / "tests" / "fixtures" / "sim-calibration", "--out",
                            tmp_path / "none" / "h.yaml")  # a folder that does not exist: named, no traceback
    assert run.returncode == 1 and run.stderr.startswith(f"calibrate_headset: {tmp_path / 'none' / 'h.yaml'}: cannot "
                                                         f"write ("), run.stderr
    assert not (tmp_path / "h.yaml").exists()

# SPDX-License-Identifier: Apache-2.0
"""The real-time tracker from Python: deterministic replay against the replay tracker, real-time
replay's accounting of every frame, the CSV sink, and OSC received by python-osc (an independent
implementation of the protocol)."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading

import hmdtrack
import numpy as np
import pytest


def _drain(tracker):
    out = []
    while True:
        r = tracker.next(2.0)
        if r is None:
            return out
        out.append(r)


def test_deterministic_live_replay_equals_the_replay_tracker(real_recording, default_model):
    expected = list(hmdtrack.Tracker(str(real_recording), str(default_model)))
    live = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model))
    live.start()
    got = _drain(live)
    live.stop()
    assert [r.timestamp for r in got] == [r.timestamp for r in expected]
    np.testing.assert_allclose(np.stack([r.z for r in got]), np.stack([r.z for r in expected]), atol=1e-6)
    assert [r.sequence for r in got] == list(range(len(got)))
    assert all(0 < r.confidence <= 1 and r.is_valid for r in got)
    # z is a view into the result, kept alive by it.
    z = got[0].z
    del got
    assert np.isfinite(z).all() and z.shape == (256,)


def test_realtime_replay_accounts_for_every_frame(real_recording, default_model):
    live = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model), realtime=True, speed=2.0)
    live.start()
    got = _drain(live)
    live.stop()
    s = live.stats
    assert s["delivered"] + s["pool_exhausted"] == 172  # every recorded headset frame left the source
    # ... and went into the pipeline or was dropped by the capture queue (the pipeline fell behind) ...
    assert s["frames_in"] + s["capture_dropped"] == s["delivered"]
    sync = s["sync"]
    assert sum(sync["pushed"]) + sum(sync["out_of_order"]) == s["frames_in"]
    # ... and every frame that reached the synchronizer is in a set, or counted unmatched or left over.
    for role in range(3):
        assert sync["pushed"][role] == sync["sets"] + sync["unmatched"][role] + sync["flushed"][role]
    assert len(got) == s["results"] == sync["sets"]
    assert all(r.latency_ns > 0 for r in got)


def test_csv_sink_writes_the_ground_truth_table_format(tmp_path, real_recording, default_model):
    path = tmp_path / "z.csv"
    live = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model), csv=str(path))
    live.start()
    got = _drain(live)
    live.stop()
    del live  # closes the file
    lines = path.read_text().splitlines()
    assert lines[0] == "#timestamp [ns]," + ",".join(f"z{i}" for i in range(256))
    assert len(lines) == 1 + len(got)
    first = lines[1].split(",")
    assert int(first[0]) == got[0].timestamp
    np.testing.assert_allclose([float(v) for v in first[1:]], got[0].z, rtol=1e-7)


def test_osc_round_trip_through_python_osc(real_recording, default_model):
    dispatcher_mod = pytest.importorskip("pythonosc.dispatcher")
    from pythonosc import osc_server

    received = {"z": [], "status": []}
    dispatcher = dispatcher_mod.Dispatcher()
    dispatcher.map("/hmdtrack/z", lambda _addr, *args: received["z"].append(args))
    dispatcher.map("/hmdtrack/status", lambda _addr, *args: received["status"].append(args))
    server = osc_server.ThreadingOSCUDPServer(("127.0.0.1", 0), dispatcher)
    # A socket buffer large enough for the whole burst of a deterministic replay.
    server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    port = server.server_address[1]
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        live = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model), osc=("127.0.0.1", port))
        live.start()
        got = _drain(live)
        live.stop()
        deadline = threading.Event()
        for _ in range(100):
            if len(received["z"]) >= len(got) and len(received["status"]) >= len(got):
                break
            deadline.wait(0.05)
    finally:
        server.shutdown()
    assert len(received["z"]) == len(got) and len(received["status"]) == len(got)
    by_time = {args[0]: args[1:] for args in received["z"]}
    for r in got:
        np.testing.assert_array_equal(np.array(by_time[r.timestamp], np.float32), r.z)  # float32, exact
    t, confidence, valid, latency_ms = received["status"][0]
    assert t == got[0].timestamp and confidence == pytest.approx(got[0].confidence) and valid == 1
    assert latency_ms == pytest.approx(got[0].latency_ns / 1e6, rel=1e-5)


def test_osc_refuses_a_bad_destination(real_recording, default_model):
    with pytest.raises(hmdtrack.Error, match="port"):
        hmdtrack.LiveTracker.replay(str(real_recording), str(default_model), osc=("127.0.0.1", 70000))
    with pytest.raises(hmdtrack.Error, match="resolve"):
        hmdtrack.LiveTracker.replay(str(real_recording), str(default_model), osc=("no-such-host.invalid", 9000))


def test_the_sdk_reads_the_calibration_tools_file_and_crops_with_it(tmp_path, real_recording, default_model):
    pytest.importorskip("scipy")
    from hmdtrack_calibration.geometry import CameraModel
    from hmdtrack_calibration.headset_file import Crop, HeadsetCalibration, HeadsetCamera, write_headset_calibration

    reader = hmdtrack.RecordingReader(str(real_recording))
    boxes = {"mouth": Crop(8, 10, 64, 64), "eye_left": Crop(0, 0, 96, 96, 90.0, "horizontal"),
             "eye_right": Crop(20, 16, 60, 60, 0.0, "vertical")}
    cams = {}
    for c in reader.cameras:
        model = CameraModel.from_intrinsics(c.width, c.height, c.intrinsics, c.distortion)
        cams[c.role] = HeadsetCamera(c.role, model, np.array(c.T_BS).reshape(4, 4), boxes[c.role])
    path = tmp_path / "headset.yaml"
    write_headset_calibration(path, HeadsetCalibration(cams, np.eye(4), "sim-0", "board"))
    cal = hmdtrack.HeadsetCalibration.load(str(path))
    assert cal.crops == {"mouth": (8, 10, 64, 64, 0, "none"), "eye_left": (0, 0, 96, 96, 90, "horizontal"),
                         "eye_right": (20, 16, 60, 60, 0, "vertical")}
    np.testing.assert_allclose(cal.T_head_cam["mouth"], reader.cameras[0].T_BS)
    with_file = list(hmdtrack.Tracker(str(real_recording), str(default_model), calibration=str(path)))
    plain = list(hmdtrack.Tracker(str(real_recording), str(default_model)))
    # The crops change what the encoder sees (over the recording: a session-normalized model's first frame is
    # its session's mean, whatever it shows).
    assert not np.allclose(np.stack([r.z for r in with_file]), np.stack([r.z for r in plain]))
    live = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model), calibration=str(path))
    live.start()
    got = _drain(live)
    live.stop()
    np.testing.assert_allclose(np.stack([r.z for r in got]), np.stack([r.z for r in with_file]), atol=1e-6)
    bad = tmp_path / "bad.yaml"
    bad.write_text(path.read_text().replace("x: 8", "x: 90", 1))
    with pytest.raises(hmdtrack.Error, match="crop"):
        hmdtrack.Tracker(str(real_recording), str(default_model), calibration=str(bad))
    # hmdtrack run says that the bundled model, trained on whole images, was not trained on such crops.
    run = subprocess.run([sys.executable, "-m", "hmdtrack", "run", "--recording", str(real_recording), "--model",
                          str(default_model), "--calibration", str(path), "--quiet"], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    assert (f"was trained by hmdtrack train, on each camera's whole image; the crop boxes of {path} show it another "
            f"view of the face") in run.stderr
    assert f"crop boxes from {path}: mouth, eye_left, eye_right\n" in run.stderr
    partial = tmp_path / "mouth-only.yaml"  # a file without the eyes' cameras: they keep their whole images, said so
    text = path.read_text()
    partial.write_text(text[:text.index("  eye_left:")])
    run = subprocess.run([sys.executable, "-m", "hmdtrack", "run", "--recording", str(real_recording), "--model",
                          str(default_model), "--calibration", str(partial), "--quiet"], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    assert (f"crop boxes from {partial}: mouth (eye_left, eye_right: the whole image; the file has no box for it)"
            in run.stderr), run.stderr
    # Made at twice the mouth camera's resolution, its box still lies inside the camera's images: refused all the same.
    mouth = reader.cameras[[c.role for c in reader.cameras].index("mouth")]
    text = path.read_text()
    first = re.search(r"resolution: \[\d+, \d+\]", text)
    assert first and text.index("mouth:") < first.start() < text.index("eye_left:")
    other = tmp_path / "other-resolution.yaml"
    other.write_text(text[:first.start()] + f"resolution: [{2 * mouth.width}, {2 * mouth.height}]" + text[first.end():])
    message = (f"crop box of mouth was made for {2 * mouth.width}x{2 * mouth.height} images (the headset calibration's "
               f"resolution of that camera), the camera's are {mouth.width}x{mouth.height}")
    with pytest.raises(hmdtrack.Error, match=re.escape(message)):
        hmdtrack.Tracker(str(real_recording), str(default_model), calibration=str(other))
    with pytest.raises(hmdtrack.Error, match=re.escape(message)):
        hmdtrack.LiveTracker.replay(str(real_recording), str(default_model), calibration=str(other))


@pytest.mark.parametrize("copy", [False, True], ids=["zero-copy", "copy"])
def test_frames_pushed_from_numpy_give_the_replay_trackers_z(real_recording, default_model, copy):
    import sys

    reader = hmdtrack.RecordingReader(str(real_recording))
    expected = list(hmdtrack.Tracker(str(real_recording), str(default_model)))[:24]  # the hold and after
    cams = [{"role": c.role, "width": str(c.width), "height": str(c.height), "rate_hz": str(c.rate_hz)}
            for c in reader.cameras]
    hold_end = reader.neutral_hold_end  # the replay tracker takes the recording's hold; pushed, it is told
    assert hold_end is not None and expected[0].timestamp < hold_end < expected[-1].timestamp
    live = hmdtrack.LiveTracker.push_source(cams, str(default_model), realtime=False)
    live.start()
    images, got = [], []
    for r in expected:  # each headset frame's three images, at their own timestamps
        live.set_neutral_hold(r.timestamp < hold_end)  # applies to the sets staged after it: one set at a time
        for k, role in enumerate(hmdtrack.ROLES):
            cam = reader.camera_for_role(role)
            image = reader.read_image(cam, int(r.frame_index[k]))
            images.append(image)
            assert live.push(role, image, int(r.frame_timestamps[k]), copy=copy)
        got.append(live.next(5.0))
    live.stop()
    assert [g.timestamp for g in got] == [r.timestamp for r in expected]
    np.testing.assert_allclose(np.stack([g.z for g in got]), np.stack([r.z for r in expected]), atol=1e-6)
    # The lent arrays are let go once the pipeline is done with them: each is held as often as an
    # array that was never pushed.
    del live, image
    images.append(np.zeros(4))  # never pushed, held by the list alone, like the pushed ones now
    assert len({sys.getrefcount(im) for im in images}) == 1
    with pytest.raises(hmdtrack.Error, match="not a push source"):
        replay = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model))
        replay.push("mouth", images[0], 1)


@pytest.mark.parametrize("copy", [False, True], ids=["zero-copy", "copy"])
def test_a_pushed_image_must_be_the_declared_cameras(default_model, copy):
    cams = [{"role": role, "width": "8", "height": "6"} for role in hmdtrack.ROLES]
    live = hmdtrack.LiveTracker.push_source(cams, str(default_model), realtime=False)
    live.start()
    # Each refused before a byte is read: a short image copied would have been read past its end.
    for image, why in [(np.zeros((2, 8), np.uint8), "frame is 8x2 gray8, declared 8x6 gray8"),
                       (np.zeros((6, 4), np.uint8), "frame is 4x6 gray8, declared 8x6 gray8"),
                       (np.zeros((6, 8), np.uint16), "frame is 8x6 gray16, declared 8x6 gray8"),
                       (np.zeros((6, 8), np.float32), "uint8 or uint16"),
                       (np.zeros(48, np.uint8), "2-D numpy array"),
                       (np.zeros((12, 8), np.uint8)[::-2], "stride -16 is less than a row of 8 bytes"),
                       (np.zeros((6, 16), np.uint8)[:, ::2], "rows must be contiguous")]:
        with pytest.raises(hmdtrack.Error, match=why):
            live.push("mouth", image, 1000, copy=copy)
    assert live.stats["frames_in"] == 0
    # Read-only memory (a driver's buffer, np.frombuffer) is pushed as it is, and so is a row stride wider than
    # the image (a view into a padded buffer).
    read_only = np.frombuffer(bytes(48), np.uint8).reshape(6, 8)
    assert live.push("mouth", read_only, 1000, copy=copy)
    assert live.push("eye_left", np.zeros((6, 12), np.uint8)[:, :8], 1000, copy=copy)
    live.stop()


def test_the_end_of_a_pushed_stream_flushes_it_and_finishes_the_tracker(real_recording, default_model):
    reader = hmdtrack.RecordingReader(str(real_recording))
    expected = list(hmdtrack.Tracker(str(real_recording), str(default_model)))
    cams = [{"role": c.role, "width": str(c.width), "height": str(c.height), "rate_hz": str(c.rate_hz)}
            for c in reader.cameras]
    frames = sorted(((int(t), role, k) for role in hmdtrack.ROLES
                     for k, t in enumerate(reader.timestamps(reader.camera_for_role(role)))),
                    key=lambda f: f[0])  # every frame of the three cameras, in capture order (as replay gives them)
    live = hmdtrack.LiveTracker.push_source(cams, str(default_model), realtime=False)
    live.hold_neutral_for((reader.neutral_hold_end - expected[0].timestamp) / 1e9)
    dispatcher = live.on_result(lambda r: got.append(r))
    got = []
    live.start()
    for t, role, k in frames:
        assert live.push(role, reader.read_image(reader.camera_for_role(role), k), t)
    assert not live.finished
    live.end_of_stream()
    assert dispatcher.join(30.0)  # returns once the tracker has finished and every result has been taken
    assert live.finished and live.next(0.0) is None
    # Every headset frame, the last ones included, with the replay's hold.
    assert [g.timestamp for g in got] == [r.timestamp for r in expected]
    assert [g.neutral_hold for g in got] == [r.neutral_hold for r in expected]
    np.testing.assert_allclose(np.stack([g.z for g in got]), np.stack([r.z for r in expected]), atol=1e-6)
    assert not live.push("mouth", reader.read_image(reader.camera_for_role("mouth"), 0), frames[-1][0] + 1)
    assert live.stats["frames_in"] == len(frames)
    live.stop()
    replay = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model))
    with pytest.raises(hmdtrack.Error, match="not a push source"):
        replay.end_of_stream()


def test_results_by_callback_come_in_order_on_a_thread_of_their_own(real_recording, default_model):
    expected = [r.timestamp for r in hmdtrack.Tracker(str(real_recording), str(default_model))]
    live = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model))
    got, threads = [], set()

    def collect(r):
        got.append((r.sequence, r.timestamp))
        threads.add(threading.get_ident())

    dispatcher = live.on_result(collect)
    live.start()
    assert dispatcher.join(30.0)
    live.stop()
    assert [t for _, t in got] == expected and [s for s, _ in got] == list(range(len(expected)))
    assert threads and threading.get_ident() not in threads and dispatcher.delivered == len(expected)


def test_a_callbacks_exception_reaches_the_caller(real_recording, default_model):
    live = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model))
    calls = []

    def broken(r):
        calls.append(r.sequence)
        raise ValueError("callback failed")

    dispatcher = live.on_result(broken)
    live.start()
    with pytest.raises(ValueError, match="callback failed"):
        dispatcher.join(30.0)
    live.stop()  # the tracker stops cleanly although nobody took its results
    assert calls == [0] and not dispatcher.running


def test_the_type_stubs_declare_what_python_adds_to_the_tracker():
    # on_result is added to the C++ class in Python (hmdtrack/__init__.py); the generated stubs carry it
    # through bindings/python/stub_patterns.txt, with the implementation's parameters.
    import ast
    import inspect
    from pathlib import Path

    from hmdtrack import dispatch

    stub = ast.parse((Path(hmdtrack.__file__).parent / "_core.pyi").read_text())
    tracker = next(n for n in stub.body if isinstance(n, ast.ClassDef) and n.name == "LiveTracker")
    methods = {n.name: n for n in tracker.body if isinstance(n, ast.FunctionDef)}
    assert {"stop", "on_result", "start", "next"} <= set(methods)
    declared = [a.arg for a in methods["on_result"].args.args]
    assert declared == list(inspect.signature(dispatch.on_result).parameters)
    assert ast.unparse(methods["on_result"].returns) == "ResultDispatcher"
    assert any(isinstance(n, ast.ImportFrom) and n.module == "hmdtrack.dispatch" for n in stub.body)

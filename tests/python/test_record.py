# SPDX-License-Identifier: Apache-2.0
"""Recording fixtures (`hmdtrack record`, `hmdtrack.Recorder`): what is recorded reads back as it was taken — a
replayed recording frame for frame, with the same z through the tracker; pushed numpy frames; an OAK's queues
(depthai's host-side ones) — and what it refuses. The C++ side (V4L2 through the fake device, dropping and
counting): tests/cpp/test_recorder.cpp, test_v4l2.cpp."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import hmdtrack
import numpy as np
import pytest
from hmdtrack.oak import OakFeeder, dai
from test_oak import _frame


def hmdtrack_cli(*args):
    return subprocess.run([sys.executable, "-m", "hmdtrack", *args], capture_output=True, text=True, timeout=120)


def test_a_recorded_replay_is_the_recording_again_and_tracks_the_same(tmp_path, real_recording, default_model):
    out = tmp_path / "again"
    p = hmdtrack_cli("record", "--recording", str(real_recording), "--out", str(out), "--headset-id", "hmd-7", "--json")
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)
    original, copy = hmdtrack.RecordingReader(str(real_recording)), hmdtrack.RecordingReader(str(out))
    frames = sum(len(original.timestamps(original.camera_for_role(r))) for r in hmdtrack.ROLES)
    assert report["written"] == report["frames_in"] == frames and report["dropped"] == 0
    assert copy.info.headset_id == "hmd-7" and copy.info.domain == "real"
    assert copy.info.metadata["recorded_from"] == f"replay of {real_recording}"
    assert copy.neutral_hold_end == original.neutral_hold_end  # the replay's hold is kept
    for role in hmdtrack.ROLES:
        a, b = original.camera_for_role(role), copy.camera_for_role(role)
        np.testing.assert_array_equal(copy.timestamps(b), original.timestamps(a))
        for k in (0, len(original.timestamps(a)) // 2, len(original.timestamps(a)) - 1):
            np.testing.assert_array_equal(copy.read_image(b, k), original.read_image(a, k))
    for a, b in zip(original.cameras, copy.cameras):  # the cameras as they were described
        assert (a.role, a.width, a.height, a.rate_hz) == (b.role, b.width, b.height, b.rate_hz)
        assert list(b.intrinsics) == list(a.intrinsics) and any(a.intrinsics)
        assert list(b.distortion) == list(a.distortion) and list(b.T_BS) == list(a.T_BS)
    plain = tmp_path / "plain"  # without --headset-id the original's id carries over, and its domain
    assert hmdtrack_cli("record", "--recording", str(real_recording), "--out", str(plain), "--quiet").returncode == 0
    kept = hmdtrack.RecordingReader(str(plain)).info
    assert (kept.headset_id, kept.domain) == (original.info.headset_id, original.info.domain) != ("", "")
    # The tracker cannot tell them apart.
    z0 = [r.z for r in hmdtrack.Tracker(str(real_recording), str(default_model))]
    z1 = [r.z for r in hmdtrack.Tracker(str(out), str(default_model))]
    np.testing.assert_array_equal(np.stack(z1), np.stack(z0))
    # The folder holds a recording now: refused, and it is left as it was.
    again = hmdtrack_cli("record", "--recording", str(real_recording), "--out", str(out))
    assert again.returncode == 1 and "already holds a recording" in again.stderr, again.stderr
    assert hmdtrack.RecordingReader(str(out)).info.headset_id == "hmd-7"


def test_a_realtime_replay_accounts_for_every_frame(tmp_path, real_recording):
    recorder = hmdtrack.Recorder.replay(str(real_recording), str(tmp_path / "rt"), realtime=True, speed=4.0)
    recorder.start()
    assert recorder.wait(30.0)
    recorder.stop()
    s = recorder.stats
    assert s["frames_in"] == 172 and s["written"] + s["dropped"] == s["frames_in"]
    assert hmdtrack.RecordingReader(str(tmp_path / "rt")).info.metadata["recorded_by"].startswith("hmdtrack record")


@pytest.mark.parametrize("copy", [False, True], ids=["zero-copy", "copy"])
def test_pushed_frames_are_recorded_with_their_hold(tmp_path, copy):
    cams = [{"role": "mouth", "width": "6", "height": "4", "rate_hz": "30"},
            {"role": "eye_left", "width": "6", "height": "4", "format": "gray16", "rate_hz": "30"}]
    recorder = hmdtrack.Recorder.push_source(cams, str(tmp_path / "pushed"), neutral_hold=0.05)
    recorder.start()
    rng = np.random.default_rng(1)
    mouth = [rng.integers(0, 256, (4, 6), dtype=np.uint8) for _ in range(3)]
    eye = [rng.integers(0, 65536, (4, 6), dtype=np.uint16) for _ in range(3)]
    t = [2_000_000_000, 2_033_333_333, 2_066_666_667]
    for k in range(3):
        assert recorder.push("mouth", mouth[k], t[k], copy=copy)
        assert recorder.push("eye_left", eye[k], t[k] + 1000, copy=copy)
    assert not recorder.finished
    recorder.end_of_stream()
    assert recorder.wait(10.0) and recorder.finished
    recorder.stop()
    assert recorder.stats["written_by_camera"] == [3, 3]
    rec = hmdtrack.RecordingReader(str(tmp_path / "pushed"))
    assert rec.neutral_hold_end == t[0] + 50_000_000  # the first frame + 50 ms
    for role, images, offset in (("mouth", mouth, 0), ("eye_left", eye, 1000)):
        cam = rec.camera_for_role(role)
        np.testing.assert_array_equal(rec.timestamps(cam), np.array(t) + offset)
        for k in range(3):
            np.testing.assert_array_equal(rec.read_image(cam, k), images[k])
    with pytest.raises(hmdtrack.Error, match="frame is 5x4 gray8, declared 6x4 gray8"):
        recorder.push("mouth", np.zeros((4, 5), np.uint8), t[-1] + 1)
    with pytest.raises(hmdtrack.Error, match="not a push source"):
        hmdtrack.Recorder.replay("tests/fixtures/sim-real", str(tmp_path / "r")).push("mouth", mouth[0], 1)


def test_an_oaks_queues_are_recorded_through_the_feeder(tmp_path, real_recording):
    reader = hmdtrack.RecordingReader(str(real_recording))
    cams = [{"role": c.role, "width": str(c.width), "height": str(c.height), "rate_hz": str(c.rate_hz)}
            for c in reader.cameras if c.role in hmdtrack.ROLES]
    recorder = hmdtrack.Recorder.push_source(cams, str(tmp_path / "oak"))
    queues = {role: dai.MessageQueue(role, 64, True) for role in hmdtrack.ROLES}
    recorder.start()
    feeder = OakFeeder(recorder, queues).start()  # a Recorder takes the frames as a tracker would
    for role in hmdtrack.ROLES:
        cam = reader.camera_for_role(role)
        for k, ts in enumerate(reader.timestamps(cam)[:20]):
            queues[role].send(_frame(reader.read_image(cam, k), int(ts), sequence=k))
    for _ in range(1000):  # closing a queue discards what it still holds: the device goes once all is taken
        if recorder.stats["frames_in"] == 60:
            break
        time.sleep(0.005)
    for q in queues.values():
        q.close()
    assert feeder.join(10.0) and recorder.wait(10.0)
    recorder.stop()
    rec = hmdtrack.RecordingReader(str(tmp_path / "oak"))
    for role in hmdtrack.ROLES:
        a, b = reader.camera_for_role(role), rec.camera_for_role(role)
        np.testing.assert_array_equal(rec.timestamps(b), reader.timestamps(a)[:20] // 1000 * 1000)  # microseconds
        np.testing.assert_array_equal(rec.read_image(b, 7), reader.read_image(a, 7))


def test_record_says_what_it_needs(tmp_path, real_recording):
    for args, why in [((), "give one of --recording DIR, --v4l2"),
                      (("--recording", str(real_recording), "--v4l2", "mouth=/dev/video0"), "give one of"),
                      (("--recording", str(real_recording), "--seconds", "0"), "--seconds must be positive"),
                      (("--recording", str(real_recording), "--neutral-hold", "-1"), "--neutral-hold must not be"),
                      (("--v4l2", "mouth"), "--v4l2 expects ROLE=DEVICE, got 'mouth'"),
                      (("--v4l2", "mouth=/dev/video0", "--v4l2-size", "big"), "--v4l2-size must be WIDTHxHEIGHT"),
                      (("--oak", "mouth:CAM_A"), "--oak expects ROLE=SOCKET")]:
        p = hmdtrack_cli("record", "--out", str(tmp_path / "x"), *args)
        assert p.returncode == 2 and why in p.stderr, (args, p.stderr)
    p = hmdtrack_cli("record", "--out", str(tmp_path / "x"), "--v4l2", "mouth=/dev/hmdtrack-none")
    assert p.returncode == 1 and "/dev/hmdtrack-none" in p.stderr, p.stderr
    from hmdtrack.oak import devices

    if not devices():  # an OAK attached would be recorded
        p = hmdtrack_cli("record", "--out", str(tmp_path / "x"), "--oak", "mouth=CAM_A", "--seconds", "1")
        assert p.returncode == 1 and "no OAK device found" in p.stderr, p.stderr
    assert not (tmp_path / "x").exists()  # nothing written where nothing was recorded
    with pytest.raises(hmdtrack.Error, match="neutral hold lasts a positive time"):
        hmdtrack.Recorder.replay(str(real_recording), str(tmp_path / "y"), neutral_hold=0.0)


def test_a_recording_that_fails_is_left_incomplete_and_says_why(tmp_path, real_recording):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(real_recording, broken)
    reader = hmdtrack.RecordingReader(str(broken))
    (broken / reader.image_path(reader.camera_for_role("mouth"), 5)).write_bytes(b"not a PNG")
    p = hmdtrack_cli("record", "--recording", str(broken), "--out", str(tmp_path / "copy"))
    assert p.returncode == 1 and "hmdtrack record: error:" in p.stderr, p.stderr
    assert not (tmp_path / "copy" / "hmdtrack.yaml").exists()
    with pytest.raises(hmdtrack.Error):
        hmdtrack.RecordingReader(str(tmp_path / "copy"))
    # Abandoned from Python (what the command does when an OAK's feeding fails): nothing kept, nothing raised.
    recorder = hmdtrack.Recorder.push_source([{"role": "mouth", "width": "4", "height": "2"}], str(tmp_path / "gone"))
    recorder.start()
    assert recorder.push("mouth", np.zeros((2, 4), np.uint8), 10, copy=True)
    recorder.abandon()
    assert not recorder.failed and not (tmp_path / "gone" / "hmdtrack.yaml").exists()

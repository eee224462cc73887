# SPDX-License-Identifier: Apache-2.0
"""samples/python: what an integrator copies runs, and tracks as the replay Tracker does (samples/cpp:
test_installed_sdk.py)."""

from __future__ import annotations

import subprocess
import sys

import hmdtrack
import numpy as np
from conftest import REPO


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

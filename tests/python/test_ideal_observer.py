# SPDX-License-Identifier: Apache-2.0
"""scripts/ideal_observer.py: it reads the frames the simulator records, and reads them right."""

from __future__ import annotations

import hmdtrack
import numpy as np
from hmdtrack_models.sim.expression import INDEX, NAMES
from hmdtrack_models.sim.session import ROLES, SessionConfig, session_states, simulate
from repo_scripts import script

observer = script("ideal_observer")
SIZE = 32


def test_its_renderers_and_noise_are_those_of_the_recording(tmp_path):
    """The observer's frames are the recording's, bit for bit: the same face, slip, expression and noise
    (a clean session, so the exposure is 1 and no frame is dropped)."""
    config = SessionConfig(out=tmp_path / "r", frames=3, fps=15, seed=41, identity=7, width=SIZE, height=SIZE,
                           clean=True, workers=1, progress=False)
    reader = hmdtrack.RecordingReader(str(simulate(config)))
    session = observer.session(7, 41, 3, 15, SIZE)
    cams, states = observer.renderers(session), session_states(session)  # what the observer's main reads
    for c, role in enumerate(ROLES):
        clean = cams[role]._render_linear(states[2])[0]
        frame = cams[role]._sensor(clean, np.random.default_rng([41, 7, 2, c]), 1.0)
        np.testing.assert_array_equal(np.floor(np.clip(frame + 0.5, 0, 255)).astype(np.uint8),
                                      reader.read_image(c, 2))


def test_a_noise_free_frame_is_read_to_within_half_a_grid_step():
    # 64 pixels: at 32 the point-sampled pupil moves by whole pixels, and the cost is flat over a step.
    cams = list(observer.renderers(observer.session(9, 3000, 600, 15, 64)).values())
    s = np.zeros(len(NAMES))
    s[INDEX["gaze_yaw"]], s[INDEX["vergence"]] = 0.3, 0.3
    grid = 0.3 + 0.0137 + 0.02 * np.arange(-20, 21)  # the truth between two grid points
    rng = np.random.default_rng(0)
    reading = observer.estimate(cams, s, INDEX["gaze_yaw"], grid, 1, rng, fallback=-1.0, noise=False)
    assert abs(reading - 0.3) < 0.01
    # With the sensor's noise the reading moves, and still lands near the truth.
    noisy = observer.estimate(cams, s, INDEX["gaze_yaw"], grid, 1, rng, fallback=-1.0)
    assert noisy != reading and abs(noisy - 0.3) < 0.1


def test_what_no_camera_sees_gets_the_fallback_and_a_still_parameter_is_not_read():
    cams = observer.renderers(observer.session(9, 3000, 600, 15, SIZE))
    closed = np.zeros(len(NAMES))
    grid = np.linspace(0.0, 0.5, 11)
    rng = np.random.default_rng(0)
    # The mouth camera does not see the left eye blink.
    assert observer.estimate([cams["mouth"]], closed, INDEX["blink_left"], grid, 1, rng, fallback=0.25) == 0.25
    assert observer.estimate([cams["eye_left"]], closed, INDEX["blink_left"], grid, 1, rng, fallback=0.25) != 0.25
    states = np.tile(closed, (5, 1))
    states[:, INDEX["jaw_open"]] = np.linspace(0.1, 0.5, 5)
    result = observer.read(cams, states, "brow_raise", [1], np.arange(5), seed=0)
    assert result == {"moving": False}
    jaw = observer.read(cams, states, "jaw_open", [1, 2], np.arange(5), seed=0)
    assert set(jaw) == {"moving", "std_in_recording", f"{SIZE}px", f"{SIZE // 2}px"}
    assert jaw[f"{SIZE}px"]["r2"] > 0.9

# SPDX-License-Identifier: Apache-2.0
"""Hardware-in-the-loop style replay: the C++ tracker on the bundled recording against an independent
Python pipeline on the same frames."""

from __future__ import annotations

import hmdtrack
import numpy as np
import pytest
import reference


def test_one_z_per_complete_headset_frame_with_its_timestamps(real_recording, default_model):
    results = list(hmdtrack.Tracker(str(real_recording), str(default_model)))
    expected = reference.complete_sets(real_recording)
    assert len(expected) == 52  # 60 instants, 16 frames dropped by the simulated cameras (DEVELOPERS.md)
    assert [r.timestamp for r in results] == [s["mouth"][0] for s in expected]
    for r, s in zip(results, expected):
        assert list(r.frame_timestamps) == [s[role][0] for role in hmdtrack.ROLES]
        assert list(r.skew_ns) == [s[role][0] - s["mouth"][0] for role in hmdtrack.ROLES]
        assert r.z.shape == (256,) and r.y.shape == (256,) and r.log_sigma.shape == (256,)


def test_stats_count_every_frame(real_recording, default_model):
    tracker = hmdtrack.Tracker(str(real_recording), str(default_model))
    n = sum(1 for _ in tracker)
    s = tracker.stats
    sync = s["sync"]
    assert s["results"] == n == sync["sets"]
    reader = hmdtrack.RecordingReader(str(real_recording))
    total = sum(reader.frame_count(c) for c in range(3))
    assert s["frames_in"] == total
    # Every frame either went into a set or was counted as dropped.
    assert 3 * n + sum(sync["unmatched"]) + sum(sync["out_of_order"]) + sum(sync["flushed"]) == total


def test_z_matches_an_independent_python_pipeline(real_recording, default_model):
    ours = list(hmdtrack.Tracker(str(real_recording), str(default_model), intra_op_threads=1))
    ref = reference.run(real_recording, default_model)
    assert len(ours) == len(ref)
    worst = 0.0
    for r, (t, z) in zip(ours, ref):
        assert r.timestamp == t
        worst = max(worst, float(np.max(np.abs(r.z.astype(np.float64) - z))))
    # Same ONNX graph and the same float32 inputs up to resize rounding: differences come from
    # float32 accumulation order in ORT's kernels and in the resize, well below 1e-4 for |z| ~ 0.1.
    assert worst < 1e-4
    # The model's z depends on the images: otherwise this comparison proves little.
    zs = np.stack([r.z for r in ours])
    assert float(zs.std(axis=0).mean()) > 1e-3


def test_preprocessor_matches_reference(real_recording, default_model):
    reader = hmdtrack.RecordingReader(str(real_recording))
    package = hmdtrack.ModelPackage.load(str(default_model))
    for cam in reader.cameras:
        spec = next(i for i in package.inputs if i["role"] == cam.role)
        pre = hmdtrack.Preprocessor(package, cam.role, cam.width, cam.height)
        img = reader.read_image(reader.camera_for_role(cam.role), 3)
        want = reference.preprocess(img, spec["width"], spec["height"], spec["mean"], spec["std"])
        np.testing.assert_allclose(pre.run(img), want, atol=1e-5)


def test_crop_changes_what_the_encoder_sees(real_recording, default_model):
    # Over the recording: a session-normalized model's first frame is its session's mean, whatever it shows.
    full = np.stack([r.z for r in hmdtrack.Tracker(str(real_recording), str(default_model))])
    crops = {"mouth": (10, 20, 70, 60)}
    cropped = np.stack([r.z for r in hmdtrack.Tracker(str(real_recording), str(default_model), crops=crops)])
    assert not np.allclose(full, cropped)
    with pytest.raises(hmdtrack.Error, match="not inside the 96x96 image"):
        hmdtrack.Tracker(str(real_recording), str(default_model), crops={"mouth": (100, 100, 64, 64)})


def test_headset_frames_are_what_the_encoder_is_fed(real_recording, default_model):
    """HeadsetFrames (for training and debugging) yields the tracker's very inputs: running the encoder
    on them gives the tracker's mu_y."""
    package = hmdtrack.ModelPackage.load(str(default_model))
    frames = list(hmdtrack.HeadsetFrames(str(real_recording), package.inputs))
    results = list(hmdtrack.Tracker(str(real_recording), str(default_model)))
    assert [f["timestamp"] for f in frames] == [r.timestamp for r in results]
    encoder = hmdtrack.Encoder(package)
    hold_end = hmdtrack.RecordingReader(str(real_recording)).neutral_hold_end  # the tracker takes the hold
    for f, r in zip(frames, results):
        encoder.neutral_hold = f["timestamp"] < hold_end
        x = f["inputs"]
        assert x["mouth"].shape == (64, 64) and x["mouth"].dtype == np.float32
        mu, _ = encoder.run(x["mouth"], x["eye_left"], x["eye_right"])
        np.testing.assert_array_equal(mu, r.y)
    with pytest.raises(hmdtrack.Error, match="one entry per role"):
        hmdtrack.HeadsetFrames(str(real_recording), package.inputs[:2])

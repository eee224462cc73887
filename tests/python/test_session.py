# SPDX-License-Identifier: Apache-2.0
"""Session normalization: each image standardized with the statistics of its own session (a recording in
training, the frames so far at run time), from the formula to the runtime's running statistics."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import hmdtrack  # noqa: E402
from conftest import copy_tree, package_with_manifest  # noqa: E402
from hmdtrack_models.data import load_recordings  # noqa: E402
from hmdtrack_models.encoder import (  # noqa: E402
    causal_session_standardize,
    session_standardize,
    session_statistics,
)
from hmdtrack_models.evaluate import evaluate, scores  # noqa: E402
from hmdtrack_models.export import export_checkpoint  # noqa: E402
from hmdtrack_models.train import (  # noqa: E402
    TrainConfig,
    _of_frames,
    _seen,
    _session_statistics,
    load_checkpoint,
    train,
)
from hmdtrack_models.vae import input_noise  # noqa: E402


def session_config(tmp_path, real_recording, synthetic_recording, **kw):
    args = {"real": [str(real_recording)], "synthetic": [str(synthetic_recording)], "out": str(tmp_path / "t"),
            "steps": 3, "batch": 4, "input_size": 32, "base_width": 4, "decoder_width": 8, "checkpoint_every": 3,
            "threads": 1, "highpass_sigma": 2, "session_normalization": True}
    args.update(kw)
    return TrainConfig(**args)


def frames_of(recording, package):
    """The recording's headset frames as the package's encoder takes them: a list of per-frame inputs, and the
    same as tensors [N, 1, H, W] per role."""
    frames = list(hmdtrack.HeadsetFrames(str(recording), package.inputs))
    return frames, {r: torch.from_numpy(np.stack([f["inputs"][r] for f in frames])[:, None]) for r in hmdtrack.ROLES}


def run_all(encoder, frames, hold_end: int | None = None) -> np.ndarray:
    """mu_y of each frame, in order; the frames before `hold_end` (ns) marked as the session's neutral hold."""
    ys = []
    for f in frames:
        encoder.neutral_hold = hold_end is not None and f["timestamp"] < hold_end
        ys.append(encoder.run(*(f["inputs"][r] for r in hmdtrack.ROLES))[0])
    return np.array(ys)


def test_session_standardization_against_a_hand_computation():
    g = torch.Generator().manual_seed(0)
    h = torch.randn(7, 1, 3, 4, generator=g, dtype=torch.float64) * 0.3 + torch.linspace(0, 1, 12).view(1, 1, 3, 4)
    floor = 0.1
    # Frame t by the formula, from the frames up to it, in numpy.
    x = h.numpy()
    for t in range(len(x)):
        m = x[:t + 1].mean(axis=0)
        var = x[:t + 1].var(axis=0).mean()
        want = (x[t] - m) / np.sqrt(var + floor ** 2)
        np.testing.assert_allclose(causal_session_standardize(h, floor)[t].numpy(), want, atol=1e-12)
        # The deployed graph's form: the earlier frames' running means and their number, then this frame.
        mean, square = (torch.from_numpy(x[:t].mean(axis=0, keepdims=True) if t else np.zeros((1, 1, 3, 4))),
                        torch.from_numpy((x[:t] ** 2).mean(axis=0, keepdims=True) if t else np.zeros((1, 1, 3, 4))))
        got = session_standardize(h[t:t + 1], mean, square, torch.tensor([float(t)], dtype=torch.float64), floor)
        np.testing.assert_allclose(got[0].numpy(), want, atol=1e-12)
    # The first frame is its own mean: nothing moves yet. The last frame sees the whole session's statistics.
    assert np.abs(causal_session_standardize(h, floor)[0].numpy()).max() == 0
    mean, spread = session_statistics(h, floor)
    np.testing.assert_allclose(((h[-1:] - mean) / spread).numpy(), causal_session_standardize(h, floor)[-1:].numpy(),
                               atol=1e-12)


def test_training_standardizes_each_recording_with_its_own_statistics(tmp_path, real_recording, synthetic_recording):
    cfg = session_config(tmp_path, real_recording, synthetic_recording)
    ckpt = train(cfg, progress=False)
    model, cfg, _ = load_checkpoint(ckpt)
    enc = model.encoder
    assert enc.session_normalization and enc.config()["session_normalization"]
    # The per-modality standardization is not used: it stays the identity.
    for r in hmdtrack.ROLES:
        assert torch.all(getattr(enc, f"pixel_mean_{r}") == 0) and torch.all(getattr(enc, f"pixel_spread_{r}") == 1)
    data = load_recordings([str(synthetic_recording), str(real_recording)], cfg.inputs())
    session = _session_statistics(enc, data)
    H = {r: torch.from_numpy(data.inputs[r]) for r in hmdtrack.ROLES}
    seen, _ = _seen(enc, H, torch.Generator().manual_seed(0), replace(cfg, augment=False),
                    _of_frames(session, data.recording))
    for k in range(2):  # each recording's own frames: mean 0 per pixel, its own spread
        mine = data.recording == k
        for r in hmdtrack.ROLES:
            x = seen[r][torch.from_numpy(mine)].double()
            assert x.mean(dim=0).abs().max() < 1e-5
            h = enc.input_transform(H[r][torch.from_numpy(mine)], r).double()
            v = h.var(dim=0, unbiased=False).mean()
            expected = float(v / (v + enc.session_floor ** 2))  # mean variance v over v + floor²
            np.testing.assert_allclose(float(x.var(dim=0, unbiased=False).mean()), expected, rtol=1e-4)
    # The two recordings' light differs: standardized with the other one's statistics, a frame would not be.
    other = _of_frames(session, 1 - data.recording)
    swapped, _ = _seen(enc, H, torch.Generator().manual_seed(0), replace(cfg, augment=False), other)
    assert swapped["mouth"][torch.from_numpy(data.recording == 0)].mean(dim=0).abs().max() > 0.1


def test_input_noise_is_white_with_a_uniform_level_per_image():
    x = torch.full((1000, 1, 64, 64), 0.5)
    noisy = input_noise(x, 2.0, torch.Generator().manual_seed(1))
    assert abs(float((noisy - x).mean())) < 1e-3  # white, zero-mean noise on top of the image
    std = (noisy - x).flatten(1).std(dim=1)  # per image k ~ U(0, 2): its quantiles are the uniform's
    np.testing.assert_allclose(np.quantile(std.numpy(), [0.1, 0.5, 0.9]), [0.2, 1.0, 1.8], atol=0.08)
    assert float(std.max()) < 2.05
    std = (input_noise(x, 2.0, torch.Generator().manual_seed(1), min_std=1.5) - x).flatten(1).std(dim=1)
    np.testing.assert_allclose(np.quantile(std.numpy(), [0.1, 0.5, 0.9]), [1.55, 1.75, 1.95], atol=0.03)
    assert float(std.min()) > 1.4
    fixed = (input_noise(x, 0.5, torch.Generator().manual_seed(1), min_std=0.5) - x).flatten(1).std(dim=1)
    np.testing.assert_allclose(fixed.numpy(), 0.5, rtol=0.05)  # every image as noisy (4,096 draws: 1.1 % each)


def test_noise_augmentation_leaves_the_decoder_the_clean_input(tmp_path, real_recording, synthetic_recording):
    cfg = session_config(tmp_path, real_recording, synthetic_recording, augment_input_noise=1.0, steps=2)
    model, cfg, _ = load_checkpoint(train(cfg, progress=False))
    for r in hmdtrack.ROLES:  # D's target is the encoder's input before the noise, in the encoder's units
        assert torch.all(getattr(model, f"target_mean_{r}") == 0)
        assert torch.all(getattr(model, f"target_spread_{r}") == 1)
    data = load_recordings([str(real_recording)], cfg.inputs())
    H = {r: torch.from_numpy(data.inputs[r]) for r in hmdtrack.ROLES}
    session = _of_frames(_session_statistics(model.encoder, data), data.recording)
    seen_noisy, targets = _seen(model.encoder, H, torch.Generator().manual_seed(3), cfg, session)
    seen_clean, none = _seen(model.encoder, H, torch.Generator().manual_seed(3), replace(cfg, augment_input_noise=0.0),
                             session)
    assert none is None
    for r in hmdtrack.ROLES:  # the same augmentation draws; D's target is the input before the noise
        torch.testing.assert_close(targets[r], seen_clean[r])
        assert float((seen_noisy[r] - seen_clean[r]).std()) > 0.1
    # The noise is in the session-standardized input's units: refused without them.
    with pytest.raises(ValueError, match="needs --session-normalization"):
        train(replace(cfg, session_normalization=False, out=str(tmp_path / "plain")), progress=False)
    with pytest.raises(ValueError, match="--augment-input-noise-min must be from 0 to --augment-input-noise"):
        train(replace(cfg, augment_input_noise_min=1.5, out=str(tmp_path / "above")), progress=False)


def test_augmentation_of_a_session_standardized_image_without_high_pass(tmp_path, real_recording,
                                                                          synthetic_recording):
    # The gain scales the standardized image itself, and outside the moved image is its mean, 0 — as for a
    # high-passed one — not an intensity of 0 (which would add an offset the runtime never gives).
    cfg = session_config(tmp_path, real_recording, synthetic_recording, highpass_sigma=0.0, steps=1,
                         augment_shift=0.0, augment_scale=0.0, augment_rotation=0.0, augment_gain=0.5)
    model, cfg, _ = load_checkpoint(train(cfg, progress=False))
    data = load_recordings([str(real_recording)], cfg.inputs())
    H = {r: torch.from_numpy(data.inputs[r]) for r in hmdtrack.ROLES}
    session = _of_frames(_session_statistics(model.encoder, data), data.recording)
    plain, _ = _seen(model.encoder, H, torch.Generator().manual_seed(0), replace(cfg, augment=False), session)
    gained, _ = _seen(model.encoder, H, torch.Generator().manual_seed(0), cfg, session)
    for r in hmdtrack.ROLES:
        gain = (gained[r] * plain[r]).sum(dim=(1, 2, 3)) / (plain[r] ** 2).sum(dim=(1, 2, 3))
        assert float(gain.min()) >= 0.5 - 1e-4 and float(gain.max()) <= 1.5 + 1e-4 and float(gain.std()) > 0.1
        torch.testing.assert_close(gained[r], gain.view(-1, 1, 1, 1) * plain[r], atol=1e-5, rtol=1e-4)


def test_session_package_matches_pytorch_through_the_runtime(tmp_path, real_recording, synthetic_recording):
    ckpt = train(session_config(tmp_path, real_recording, synthetic_recording), progress=False)
    package = export_checkpoint(ckpt, tmp_path / "pkg", "session")
    manifest = json.loads((package / "manifest.json").read_text())
    assert manifest["session"]["frames"] == "session_frames"
    assert manifest["session"]["inputs"]["eye_left"]["transformed"] == "eye_left_transformed"
    p = hmdtrack.ModelPackage.load(str(package))
    model, _, _ = load_checkpoint(ckpt)
    frames, H = frames_of(real_recording, p)
    with torch.no_grad():
        want = model.encoder.encode_session(H)[0].numpy()
    encoder = hmdtrack.Encoder(p, intra_op_threads=1)
    assert encoder.session_normalized and encoder.session_frames == 0
    got = run_all(encoder, frames)
    assert encoder.session_frames == len(frames)
    assert np.abs(got - want).max() <= 1e-4  # ONNX Runtime through the C++ core, frame after frame, vs PyTorch
    # The same frame in a session of its own gives another code: the statistics are used.
    alone = hmdtrack.Encoder(p, intra_op_threads=1).run(*(frames[-1]["inputs"][r] for r in hmdtrack.ROLES))[0]
    assert np.abs(alone - got[-1]).max() > 1e-3
    # A new session starts from nothing again.
    encoder.reset_session()
    assert encoder.session_frames == 0
    again = encoder.run(*(frames[0]["inputs"][r] for r in hmdtrack.ROLES))[0]
    np.testing.assert_array_equal(again, got[0])
    # A horizon of N frames: each frame weighs 1 / (N + 1) once N are in (an exponential forgetting).
    horizon = hmdtrack.Encoder(p, intra_op_threads=1, session_horizon=3)
    enc = model.encoder
    mean = {r: torch.zeros(1, 1, *enc.input_sizes[r]) for r in hmdtrack.ROLES}
    square = {r: torch.zeros(1, 1, *enc.input_sizes[r]) for r in hmdtrack.ROLES}
    for t, frame in enumerate(frames[:10]):
        n = min(t, 3)
        with torch.no_grad():
            h = {r: enc.input_transform(H[r][t:t + 1], r) for r in hmdtrack.ROLES}
            x = {r: session_standardize(h[r], mean[r], square[r], torch.tensor([float(n)])) for r in hmdtrack.ROLES}
            expected = enc.encode_standardized(x)[0].numpy()[0]
        for r in hmdtrack.ROLES:
            mean[r] = (n * mean[r] + h[r]) / (n + 1)
            square[r] = (n * square[r] + h[r] ** 2) / (n + 1)
        assert np.abs(horizon.run(*(frame["inputs"][r] for r in hmdtrack.ROLES))[0] - expected).max() <= 1e-4


def test_eval_scores_a_session_package_as_pytorch_encodes_the_session(tmp_path, real_recording, synthetic_recording):
    ckpt = train(session_config(tmp_path, real_recording, synthetic_recording, steps=5), progress=False)
    package = export_checkpoint(ckpt, tmp_path / "pkg", "session")
    model, cfg, _ = load_checkpoint(ckpt)
    data = load_recordings([str(real_recording)], cfg.inputs())
    with torch.no_grad():
        H = {r: torch.from_numpy(data.inputs[r]) for r in hmdtrack.ROLES}
        z_torch = model.regress(model.encoder.encode_session(H)[0]).double().numpy()
    report = evaluate([str(package)], str(real_recording))
    assert report["frames"] == len(data)
    assert report["models"][0]["r2"] == pytest.approx(scores(data.z, z_torch)["r2"], abs=1e-4)


def test_int8_session_package_stays_close_to_float(tmp_path, real_recording, synthetic_recording):
    # test_train.py's int8 model (no high-pass), session-normalized.
    ckpt = train(session_config(tmp_path, real_recording, synthetic_recording, steps=30, input_size=64,
                                base_width=8, highpass_sigma=0.0), progress=False)
    package = export_checkpoint(ckpt, tmp_path / "pkg", "session", int8_calibration=real_recording)
    p = hmdtrack.ModelPackage.load(str(package))
    frames, _ = frames_of(real_recording, p)
    runs = {}
    for int8 in (False, True):
        encoder = hmdtrack.Encoder(p, intra_op_threads=1, int8=int8)
        runs[int8] = run_all(encoder, frames)
    err = runs[True] - runs[False]
    # The bound of the session-less int8 test (test_train.py).
    assert np.sqrt(np.mean(err ** 2)) < 0.06 * np.sqrt(np.mean(runs[False] ** 2))
    assert np.corrcoef(runs[True].ravel(), runs[False].ravel())[0, 1] > 0.998
    # The session statistics and the transformed images stay float: the two graphs give the same ones.
    import onnxruntime as ort
    from hmdtrack_models.export import with_session_statistics

    manifest = json.loads((package / "manifest.json").read_text())
    names = {r: r for r in hmdtrack.ROLES}
    feeds = with_session_statistics(package / "encoder.onnx", [{r: f["inputs"][r][None, None] for r in hmdtrack.ROLES}
                                                              for f in frames[:5]], manifest["session"], names)
    wanted = [manifest["session"]["inputs"][r]["transformed"] for r in hmdtrack.ROLES]
    graphs = [ort.InferenceSession(str(package / name), providers=["CPUExecutionProvider"])
              for name in ("encoder.onnx", "encoder_int8.onnx")]
    for feed in feeds:
        for a, b in zip(*(g.run(wanted, feed) for g in graphs)):
            np.testing.assert_allclose(a, b, atol=1e-6)


def test_session_encoder_refuses_frames_without_their_session(tmp_path, real_recording, synthetic_recording):
    model, _, _ = load_checkpoint(train(session_config(tmp_path, real_recording, synthetic_recording, steps=1),
                                        progress=False))
    x = torch.zeros(1, 1, 32, 32)
    with pytest.raises(ValueError, match="encode_session"):
        model.encoder(x, x, x)


def test_manifest_session_block_is_checked(tmp_path, real_recording, synthetic_recording):
    ckpt = train(session_config(tmp_path, real_recording, synthetic_recording, steps=1), progress=False)
    good = export_checkpoint(ckpt, tmp_path / "pkg", "session")

    def broken(name, change):
        return package_with_manifest(good, tmp_path / name, change)

    dup = broken("dup", lambda m: m["session"]["inputs"]["mouth"].update(square="mouth_session_mean"))
    with pytest.raises(hmdtrack.Error, match=r"session\.inputs\.mouth\.square.*distinct"):
        hmdtrack.ModelPackage.load(str(dup))
    missing = broken("missing", lambda m: m["session"]["inputs"].pop("eye_right"))
    with pytest.raises(hmdtrack.Error, match=r"session\.inputs.*eye_right"):
        hmdtrack.ModelPackage.load(str(missing))
    clash = broken("clash", lambda m: m["session"].update(frames="mu_y"))
    with pytest.raises(hmdtrack.Error, match=r"session\.frames"):
        hmdtrack.ModelPackage.load(str(clash))
    # A manifest without the block for a graph that has the session's inputs: refused when opened.
    without = broken("without", lambda m: m.pop("session"))
    with pytest.raises(hmdtrack.Error, match=r"the encoder has 10 inputs, manifest.json's 'inputs' list 3"):
        hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(without)))
    renamed = broken("renamed", lambda m: m["session"]["inputs"]["eye_left"].update(transformed="eye_left_h"))
    with pytest.raises(hmdtrack.Error, match=r"no output 'eye_left_h'"):
        hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(renamed)))
    # A graph whose running mean has another shape than its image (one that broadcasts, so that ONNX Runtime
    # itself loads the graph): refused when opened.
    import onnx
    from hmdtrack_models.package import file_entry

    model = onnx.load(str(good / "encoder.onnx"))
    mean = next(i for i in model.graph.input if i.name == "mouth_session_mean")
    mean.type.tensor_type.shape.dim[3].dim_value = 1
    wrong = copy_tree(good, tmp_path / "wrong")
    onnx.save(model, str(wrong / "encoder.onnx"))
    manifest = json.loads((wrong / "manifest.json").read_text())
    manifest["encoder"].update(file_entry(wrong, "encoder.onnx"))
    (wrong / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(hmdtrack.Error, match=r"graph input 'mouth_session_mean' has shape \[1, 1, 32, 1\], "
                                             r"manifest.json says \[1, 1, 32, 32\]"):
        hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(wrong)))


def test_live_replay_of_a_session_package_equals_the_replay_tracker(tmp_path, real_recording, synthetic_recording):
    # The live tracker warms ONNX Runtime up on blank frames before the source starts: they must not enter
    # the session's statistics, or every z after them would differ from the replay tracker's.
    ckpt = train(session_config(tmp_path, real_recording, synthetic_recording), progress=False)
    package = str(export_checkpoint(ckpt, tmp_path / "pkg", "session"))
    expected = list(hmdtrack.Tracker(str(real_recording), package))
    assert np.abs(expected[-1].z - expected[0].z).max() > 1e-4
    for reset_first in (False, True):  # reset_session() before start changes nothing: the first frame starts one
        live = hmdtrack.LiveTracker.replay(str(real_recording), package)
        if reset_first:
            live.reset_session()
        live.start()
        got = []
        while (r := live.next(2.0)) is not None:
            got.append(r)
        live.stop()
        assert [r.timestamp for r in got] == [r.timestamp for r in expected]
        np.testing.assert_allclose(np.stack([r.z for r in got]), np.stack([r.z for r in expected]), atol=1e-6)


def test_live_reset_session_starts_a_new_session_mid_stream(tmp_path, real_recording, synthetic_recording):
    ckpt = train(session_config(tmp_path, real_recording, synthetic_recording), progress=False)
    package = str(export_checkpoint(ckpt, tmp_path / "pkg", "session"))
    p = hmdtrack.ModelPackage.load(package)
    frames, _ = frames_of(real_recording, p)
    A, b = (np.load(f"{package}/regressor_{x}.npy").astype(np.float64) for x in ("A", "b"))
    # Frames pushed set by set, so that no set is encoded ahead of the test: a replay source may run the
    # whole recording through the encoder before its results are read (the result queue holds 64), and
    # where the reset lands then depends on the machine's load.
    reader = hmdtrack.RecordingReader(str(real_recording))
    sets = list(hmdtrack.Tracker(str(real_recording), package))
    cams = [{"role": c.role, "width": str(c.width), "height": str(c.height), "rate_hz": str(c.rate_hz)}
            for c in reader.cameras]
    live = hmdtrack.LiveTracker.push_source(cams, package, realtime=False)
    live.start()

    def push(results):
        for r in results:
            for k, role in enumerate(hmdtrack.ROLES):
                image = reader.read_image(reader.camera_for_role(role), int(r.frame_index[k]))
                assert live.push(role, image, int(r.frame_timestamps[k]))

    push(sets[:20])
    got = [live.next(5.0) for _ in range(20)]
    live.reset_session()  # the set the encoder runs next, set 20, starts a new session
    push(sets[20:])
    got += [live.next(5.0) for _ in sets[20:]]
    live.stop()
    assert [r.timestamp for r in got] == [r.timestamp for r in sets]
    z = np.stack([r.z for r in got]).astype(np.float64)
    np.testing.assert_allclose(z[:20], np.stack([r.z for r in sets[:20]]), atol=1e-6)  # the first session
    encoder = hmdtrack.Encoder(p, intra_op_threads=1)
    fresh = np.stack([A @ encoder.run(*(f["inputs"][r] for r in hmdtrack.ROLES))[0] + b for f in frames[20:]])
    assert np.abs(fresh - z[20:]).max() < 1e-4  # a new session from set 20 on
    assert np.abs(z[20:] - np.stack([r.z for r in sets[20:]])).max() > 1e-3  # and not the old one


def test_tracker_of_a_session_package_matches_an_independent_python_pipeline(tmp_path, real_recording,
                                                                              synthetic_recording):
    import reference

    ckpt = train(session_config(tmp_path, real_recording, synthetic_recording), progress=False)
    package = export_checkpoint(ckpt, tmp_path / "pkg", "session")
    ours = list(hmdtrack.Tracker(str(real_recording), str(package), intra_op_threads=1))
    ref = reference.run(real_recording, package)  # its own running sums over the manifest's names
    assert [r.timestamp for r in ours] == [t for t, _ in ref]
    # As test_pipeline.py's bound: the same graph and inputs up to resize rounding.
    assert max(float(np.abs(r.z.astype(np.float64) - z).max()) for r, (_, z) in zip(ours, ref)) < 1e-4


def test_translate_shows_a_session_as_the_runtime_standardizes_it(tmp_path, real_recording, synthetic_recording):
    import cv2
    from hmdtrack_models.translate import TILE, translate

    ckpt = train(session_config(tmp_path, real_recording, synthetic_recording, steps=1), progress=False)
    grid = cv2.imread(str(translate(ckpt, real_recording, tmp_path / "grid.png", frames=2)), cv2.IMREAD_GRAYSCALE)
    assert grid.shape == (54 + 2 * (3 * TILE) + 4, 3 * TILE)
    # The recording's first frame is its session's mean so far: standardized, nothing is left of it. The
    # last one, standardized with the whole recording's statistics, shows the face's movement.
    first, last = grid[54:54 + TILE], grid[54 + 3 * TILE + 4:54 + 4 * TILE + 4]
    for k in range(3):
        assert np.ptp(first[:, k * TILE:(k + 1) * TILE]) == 0
        assert np.ptp(last[:, k * TILE:(k + 1) * TILE]) > 100


def test_session_horizon_reaches_every_tracker_and_the_cli(tmp_path, real_recording, default_model):
    # The Encoder's forgetting is checked against PyTorch above; here each way of running a package passes
    # it on: the replay tracker gives the codes an Encoder with that horizon gives, frame by frame, the
    # live tracker and `hmdtrack run --session-horizon` the replay tracker's z.
    import subprocess
    import sys

    p = hmdtrack.ModelPackage.load(str(default_model))
    frames, _ = frames_of(real_recording, p)
    hold_end = hmdtrack.RecordingReader(str(real_recording)).neutral_hold_end  # the tracker takes the hold
    want = run_all(hmdtrack.Encoder(p, intra_op_threads=1, session_horizon=3), frames, hold_end)
    tracked = list(hmdtrack.Tracker(str(real_recording), str(default_model), intra_op_threads=1, session_horizon=3))
    y = np.stack([r.y for r in tracked])
    np.testing.assert_allclose(y, want, atol=1e-5)
    unforgetting = np.stack([r.y for r in hmdtrack.Tracker(str(real_recording), str(default_model))])
    assert np.abs(unforgetting - y)[10:].max() > 1e-3  # the horizon is used: later frames differ
    z = np.stack([r.z for r in tracked])
    live = hmdtrack.LiveTracker.replay(str(real_recording), str(default_model), session_horizon=3)
    live.start()
    got = []
    while (r := live.next(2.0)) is not None:
        got.append(r.z)
    live.stop()
    np.testing.assert_allclose(np.stack(got), z, atol=1e-6)
    out = tmp_path / "z.csv"
    run = subprocess.run([sys.executable, "-m", "hmdtrack", "run", "--recording", str(real_recording), "--model",
                          str(default_model), "--session-horizon", "3", "--out", str(out), "--quiet"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    table = np.array([[float(v) for v in line.split(",")] for line in out.read_text().splitlines()[1:]])
    np.testing.assert_allclose(table[:, 1:], z, atol=1e-6)
    with pytest.raises(hmdtrack.Error, match="session_horizon must be 0"):
        hmdtrack.Tracker(str(real_recording), str(default_model), session_horizon=-1)
    # The same refusal in a process whose first Encoder it is (ONNX Runtime's API not yet set up: the refused
    # encoder's empty session called into it when destroyed, and the process crashed), by the command line too.
    first = subprocess.run([sys.executable, "-m", "hmdtrack", "run", "--recording", str(real_recording), "--model",
                            str(default_model), "--session-horizon", "-1", "--quiet"],
                           capture_output=True, text=True, timeout=120)
    assert first.returncode == 1, (first.returncode, first.stderr)
    assert "session_horizon must be 0 (all frames) or positive" in first.stderr

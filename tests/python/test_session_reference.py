# SPDX-License-Identifier: Apache-2.0
"""A session reference: some cameras centred on the wearer's face at rest, held for a moment (a neutral hold),
instead of the session's mean — from the simulator's hold to the runtime's reference (docs/model-package.md,
"Session reference")."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import hmdtrack  # noqa: E402
from conftest import copy_tree, package_with_manifest, without_hold  # noqa: E402
from hmdtrack.session import SessionStatistics  # noqa: E402
from hmdtrack_models.data import load_recordings  # noqa: E402
from hmdtrack_models.encoder import causal_session_standardize, neutral_references, session_spread  # noqa: E402
from hmdtrack_models.export import export_checkpoint  # noqa: E402
from hmdtrack_models.sim.expression import NAMES, neutral_state  # noqa: E402
from hmdtrack_models.sim.session import SessionConfig, simulate  # noqa: E402
from hmdtrack_models.train import TrainConfig, _session_statistics, build_model, load_checkpoint, train  # noqa: E402

ROLES = hmdtrack.ROLES
EYES = ["eye_left", "eye_right"]


def recording(folder, domain, seed, identity, hold=0.5, frames=24):
    return simulate(SessionConfig(out=folder, domain=domain, frames=frames, fps=10, width=64, height=64, seed=seed,
                                  identity=identity, neutral_hold_s=hold, workers=1, progress=False))


@pytest.fixture(scope="module")
def held(tmp_path_factory):
    """A real and a synthetic session, each opening with a neutral hold of 0.5 s (5 frames at 10 Hz)."""
    root = tmp_path_factory.mktemp("held")
    return recording(root / "real", "real", 11, 1), recording(root / "syn", "synthetic", 12, 2)


@pytest.fixture(scope="module")
def referenced(held, tmp_path_factory):
    """A few steps of a model whose eye cameras are centred on the hold, exported."""
    real, syn = held
    root = tmp_path_factory.mktemp("referenced")
    config = TrainConfig(real=[str(real)], synthetic=[str(syn)], out=str(root / "t"), steps=4, batch=4, input_size=32,
                         base_width=4, decoder_width=8, checkpoint_every=4, threads=1, highpass_sigma=2,
                         session_normalization=True, session_reference=EYES)
    ckpt = train(config, progress=False)
    return ckpt, export_checkpoint(ckpt, root / "pkg", "referenced")


def test_the_simulator_holds_the_face_at_rest_then_follows_the_trajectory_as_without_a_hold(tmp_path):
    plain = recording(tmp_path / "plain", "real", 5, 3, hold=0.0)
    hold = recording(tmp_path / "hold", "real", 5, 3, hold=0.45)  # instants 0, 0.1 .. 0.4 s: 5 frames
    a, b = hmdtrack.RecordingReader(str(plain)), hmdtrack.RecordingReader(str(hold))
    _, t, s_plain = a.read_groundtruth("expression")
    _, _, s_hold = b.read_groundtruth("expression")
    np.testing.assert_array_equal(s_hold[:5], np.tile(neutral_state(), (5, 1)))
    np.testing.assert_array_equal(s_hold[5:], s_plain[5:])
    assert not np.allclose(s_plain[:5], s_hold[:5])
    assert s_hold[0, NAMES.index("lip_stretch")] == 0.3 and s_hold[0, NAMES.index("jaw_open")] == 0
    end = int(b.info.metadata["neutral_hold_end_ns"])
    assert t[4] < end < t[5]  # between the hold's last instant and the next,
    assert min(end - t[4], t[5] - end) > 100 * 150_000  # far from both beside the timestamps' jitter (150 µs)
    assert "neutral_hold_end_ns" not in a.info.metadata
    assert b.neutral_hold_end == end and a.neutral_hold_end is None  # the C++ reader's reading of the key
    frames = load_recordings([str(hold)], TrainConfig(input_size=32).inputs())
    assert frames.neutral.sum() == 5 and frames.neutral[:5].all()  # drops aside, the first five frames
    with pytest.raises(ValueError, match=r"--neutral-hold must be within \[0, 2.4\) s"):
        SessionConfig(out=tmp_path / "x", frames=24, fps=10, neutral_hold_s=2.4).validate()
    with pytest.raises(ValueError, match="--neutral-hold must be within"):
        SessionConfig(out=tmp_path / "x", frames=24, fps=10, neutral_hold_s=-1).validate()
    cli = subprocess.run([sys.executable, "-m", "hmdtrack", "simulate", "--out", str(tmp_path / "c"), "--frames", "4",
                          "--fps", "10", "--neutral-hold", "1", "--quiet"], capture_output=True, text=True)
    assert cli.returncode == 2 and "--neutral-hold must be within [0, 0.4) s" in cli.stderr


def test_each_frame_is_centred_on_the_hold_before_it_a_new_hold_replacing_the_old():
    g = torch.Generator().manual_seed(0)
    h = torch.randn(9, 1, 2, 3, generator=g, dtype=torch.float64)
    neutral = torch.tensor([0, 1, 1, 0, 0, 1, 1, 1, 0], dtype=torch.bool)
    reference, weight = neutral_references(h, neutral)
    # By hand: no reference before the first hold's first frame has run; then the mean of the current hold's
    # earlier frames; the second hold's first frame is still centred on the first hold.
    np.testing.assert_array_equal(weight.numpy(), [0, 0, 1, 1, 1, 1, 1, 1, 1])
    first, second = h[1:3].mean(0), h[5:8].mean(0)
    for t, want in ((2, h[1]), (3, first), (4, first), (5, first), (6, h[5]), (7, h[5:7].mean(0)), (8, second)):
        assert torch.allclose(reference[t], want), t
    x = causal_session_standardize(h, 0.1, neutral)
    n = torch.arange(1, 10, dtype=h.dtype).view(-1, 1, 1, 1)
    m, q = torch.cumsum(h, 0) / n, torch.cumsum(h * h, 0) / n
    centre = torch.where(weight.view(-1, 1, 1, 1) > 0, reference, m)
    assert torch.allclose(x, (h - centre) / session_spread(m, q, 0.1))
    assert torch.allclose(causal_session_standardize(h, 0.1, torch.zeros(9, dtype=torch.bool)),
                          causal_session_standardize(h, 0.1))


def test_training_centres_referenced_cameras_on_each_recordings_hold(held):
    real, syn = held
    config = TrainConfig(real=[str(real)], synthetic=[str(syn)], input_size=32, highpass_sigma=2,
                         session_normalization=True, session_reference=EYES)
    model = build_model(config)
    data = load_recordings([str(syn), str(real)], config.inputs())
    stats = _session_statistics(model.encoder, data)
    for k in range(2):
        idx = np.nonzero(data.recording == k)[0]
        held_idx = idx[data.neutral[idx]]
        with torch.no_grad():
            for r in ROLES:
                h = model.encoder.input_transform(torch.from_numpy(data.inputs[r][idx]), r)
                want = (model.encoder.input_transform(torch.from_numpy(data.inputs[r][held_idx]), r).mean(0)
                        if r in EYES else h.mean(0))
                assert torch.allclose(stats[r][0][k], want, atol=1e-6), (k, r)
                assert torch.allclose(stats[r][1][k].flatten(), session_spread(h.mean(0, keepdim=True),
                                                                               (h * h).mean(0, keepdim=True)).flatten())


def test_the_runtime_centres_on_the_recordings_hold_as_pytorch_does(held, referenced):
    real, _ = held
    ckpt, package = referenced
    manifest = json.loads((package / "manifest.json").read_text())
    assert manifest["session"]["reference"] == {"weight": "session_reference_weight",
                                                "inputs": {r: f"{r}_session_reference" for r in EYES}}
    assert manifest["producer"]["encoder"]["session_reference"] == EYES
    model, config, _ = load_checkpoint(ckpt)
    data = load_recordings([str(real)], config.inputs())
    H = {r: torch.from_numpy(data.inputs[r]) for r in ROLES}
    with torch.no_grad():
        held_mu = model.encoder.encode_session(H, neutral=torch.from_numpy(data.neutral))[0].numpy()
        plain_mu = model.encoder.encode_session(H)[0].numpy()
    assert np.abs(held_mu[6:] - plain_mu[6:]).max() > 1e-3  # the reference matters
    # The replay Tracker takes the hold from the recording's metadata; so does the independent Python pipeline
    # of tests/python/reference.py (its own reading of the recording, the manifest and the rule).
    import reference

    results = list(hmdtrack.Tracker(str(real), str(package)))
    got = np.stack([r.y for r in results])
    assert np.abs(got - held_mu).max() <= 1e-4
    independent = reference.run(real, package)
    assert [t for t, _ in independent] == [r.timestamp for r in results]
    assert np.abs(np.stack([z for _, z in independent]) - np.stack([r.z for r in results])).max() <= 1e-4
    # The Encoder: the hold marked by hand; unmarked, centred on the session's mean; a reset forgets the reference.
    p = hmdtrack.ModelPackage.load(str(package))
    encoder = hmdtrack.Encoder(p, intra_op_threads=1)
    assert encoder.session_referenced and not encoder.neutral_hold and encoder.reference_frames == 0
    frames = [tuple(data.inputs[r][i, 0] for r in ROLES) for i in range(len(data))]
    out = []
    for i, f in enumerate(frames):
        encoder.neutral_hold = bool(data.neutral[i])
        out.append(encoder.run(*f)[0])
    assert encoder.reference_frames == int(data.neutral.sum())
    assert np.abs(np.stack(out) - held_mu).max() <= 1e-4
    encoder.reset_session()
    assert encoder.reference_frames == 0
    assert np.abs(np.stack([encoder.run(*f)[0] for f in frames]) - plain_mu).max() <= 1e-4
    # Python's SessionStatistics (the int8 calibration's, the bench's) feeds the graph as the C++ Encoder does.
    import onnxruntime

    graph = onnxruntime.InferenceSession(str(package / "encoder.onnx"), providers=["CPUExecutionProvider"])
    stats = SessionStatistics(manifest["session"], {r: (1, 1, *data.inputs[r].shape[2:]) for r in ROLES})
    mus = []
    for i in range(len(data)):
        run = graph.run(["mu_y", *stats.outputs], {**{r: data.inputs[r][i:i + 1] for r in ROLES}, **stats.feed()})
        stats.add(run[1:], neutral=bool(data.neutral[i]))
        mus.append(run[0][0])
    assert np.abs(np.stack(mus) - held_mu).max() <= 1e-4


def test_live_neutral_hold_reaches_the_encoder(held, referenced):
    real, _ = held
    _, package = referenced
    package = str(package)
    expected = list(hmdtrack.Tracker(str(real), package))  # the recording's hold, from its metadata
    hold_end = int(hmdtrack.RecordingReader(str(real)).info.metadata["neutral_hold_end_ns"])
    reader = hmdtrack.RecordingReader(str(real))
    cams = [{"role": c.role, "width": str(c.width), "height": str(c.height), "rate_hz": str(c.rate_hz)}
            for c in reader.cameras]
    live = hmdtrack.LiveTracker.push_source(cams, package, realtime=False)
    live.start()

    def push(r):  # one set at a time, its result read before the next: the hold lands where it is set
        for k, role in enumerate(ROLES):
            image = reader.read_image(reader.camera_for_role(role), int(r.frame_index[k]))
            assert live.push(role, image, int(r.frame_timestamps[k]))
        return live.next(5.0)

    got = []
    for r in expected:
        live.set_neutral_hold(r.timestamp < hold_end)
        got.append(push(r))
    live.stop()
    assert [r.timestamp for r in got] == [r.timestamp for r in expected]
    np.testing.assert_allclose(np.stack([r.z for r in got]), np.stack([r.z for r in expected]), atol=1e-6)
    # A replay source marks its recording's hold itself.
    replay = hmdtrack.LiveTracker.replay(str(real), package)
    replay.start()
    again = []
    while (r := replay.next(2.0)) is not None:
        again.append(r)
    replay.stop()
    np.testing.assert_allclose(np.stack([r.z for r in again]), np.stack([r.z for r in expected]), atol=1e-6)
    # Never held, the push source's z is the mean-centred one: the hold is what made them agree.
    live = hmdtrack.LiveTracker.push_source(cams, package, realtime=False)
    live.start()
    unheld = np.stack([push(r).z for r in expected])
    live.stop()
    assert np.abs(unheld - np.stack([r.z for r in expected])).max() > 1e-3


def test_a_timed_hold_takes_the_frames_stamped_within_it_however_they_are_pushed(held, referenced):
    real, _ = held
    _, package = referenced
    package = str(package)
    expected = list(hmdtrack.Tracker(str(real), package))
    reader = hmdtrack.RecordingReader(str(real))
    hold_end = reader.neutral_hold_end
    cams = [{"role": c.role, "width": str(c.width), "height": str(c.height), "rate_hz": str(c.rate_hz)}
            for c in reader.cameras]
    live = hmdtrack.LiveTracker.push_source(cams, package, realtime=False)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(hmdtrack.Error, match="a neutral hold lasts a positive time"):
            live.hold_neutral_for(bad)
    # The recording's hold as a duration from its first headset frame: in the cameras' time, so every set
    # may be pushed at once (set_neutral_hold would have to wait for each: test_live_neutral_hold_...).
    live.hold_neutral_for((hold_end - expected[0].timestamp) / 1e9)
    live.start()
    for r in expected:
        for k, role in enumerate(ROLES):
            assert live.push(role, reader.read_image(reader.camera_for_role(role), int(r.frame_index[k])),
                             int(r.frame_timestamps[k]))
    got = [live.next(5.0) for _ in expected]
    live.stop()
    assert [g.timestamp for g in got] == [r.timestamp for r in expected]
    marked = [r.timestamp < hold_end for r in expected]
    assert [g.neutral_hold for g in got] == [r.neutral_hold for r in expected] == marked
    assert 0 < sum(g.neutral_hold for g in got) < len(got)
    np.testing.assert_allclose(np.stack([g.z for g in got]), np.stack([r.z for r in expected]), atol=1e-6)


def test_a_reference_without_a_hold_and_bad_holds_are_refused(held, referenced, tmp_path):
    real, syn = held
    unheld = without_hold(real, tmp_path / "unheld")
    with pytest.raises(ValueError, match=rf"{unheld}: no frame of a neutral hold .* eye_left needs"):
        train(TrainConfig(real=[str(unheld)], synthetic=[str(syn)], out=str(tmp_path / "t"), steps=1,
                          batch=2, input_size=32, base_width=4, decoder_width=8, threads=1,
                          session_normalization=True, session_reference=["eye_left"]), progress=False)
    with pytest.raises(ValueError, match="--session-reference needs --session-normalization"):
        train(TrainConfig(synthetic=[str(syn)], out=str(tmp_path / "u"), baseline=True, session_reference=["mouth"]),
              progress=False)
    with pytest.raises(ValueError, match=r"--session-reference: unknown cameras \['nose'\]"):
        train(TrainConfig(synthetic=[str(syn)], out=str(tmp_path / "v"), baseline=True, session_normalization=True,
                          session_reference=["nose"]), progress=False)
    # A hold's end that is not a timestamp: the file and the field named, in Python and in the C++ Tracker.
    bad = copy_tree(real, tmp_path / "bad")
    yaml = bad / "hmdtrack.yaml"
    yaml.write_text(yaml.read_text().replace('neutral_hold_end_ns: "', 'neutral_hold_end_ns: "soon'))
    with pytest.raises(hmdtrack.Error, match=r"bad/hmdtrack.yaml: metadata 'neutral_hold_end_ns' must be an integer"):
        load_recordings([str(bad)], TrainConfig(input_size=32).inputs())
    _, package = referenced
    with pytest.raises(hmdtrack.Error, match=r"bad/hmdtrack.yaml: metadata 'neutral_hold_end_ns' must be an integer"):
        hmdtrack.Tracker(str(bad), str(package))


def test_manifest_reference_block_is_checked(referenced, tmp_path):
    _, good = referenced

    def broken(name, change):
        return package_with_manifest(good, tmp_path / name, change)

    nose = broken("nose", lambda m: m["session"]["reference"]["inputs"].update(nose="nose_reference"))
    with pytest.raises(hmdtrack.Error, match=r"session\.reference\.inputs\.nose.*not a headset camera"):
        hmdtrack.ModelPackage.load(str(nose))
    dup = broken("dup", lambda m: m["session"]["reference"].update(weight="eye_left_session_reference"))
    with pytest.raises(hmdtrack.Error, match=r"session\.reference.*distinct"):
        hmdtrack.ModelPackage.load(str(dup))
    empty = broken("empty", lambda m: m["session"]["reference"].update(inputs={}))
    with pytest.raises(hmdtrack.Error, match=r"session\.reference\.inputs.*at least one camera"):
        hmdtrack.ModelPackage.load(str(empty))
    # A graph that takes references, its manifest without the block: refused when opened.
    without = broken("without", lambda m: m["session"].pop("reference"))
    with pytest.raises(hmdtrack.Error, match=r"the encoder has 13 inputs, manifest.json's 'inputs' and 'session' "
                                             r"list 10; not in the manifest: eye_left_session_reference, "
                                             r"eye_right_session_reference, session_reference_weight$"):
        hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(without)))


def test_run_says_when_a_referenced_model_replays_a_recording_without_a_hold(held, referenced, tmp_path):
    real, _ = held
    unheld = without_hold(real, tmp_path / "unheld")
    _, package = referenced
    assert hmdtrack.ModelPackage.load(str(package)).session_reference == EYES
    # What `run` asks the tracker it made, not the package and recording once more.
    live = hmdtrack.LiveTracker.replay(str(real), str(package))
    assert live.session_reference == EYES
    assert live.source_neutral_hold_end == hmdtrack.RecordingReader(str(real)).neutral_hold_end is not None
    assert hmdtrack.LiveTracker.replay(str(unheld), str(package)).source_neutral_hold_end is None

    def run(recording):
        return subprocess.run([sys.executable, "-m", "hmdtrack", "run", "--recording", str(recording), "--model",
                               str(package), "--quiet"], capture_output=True, text=True)

    without = run(unheld)
    assert without.returncode == 0, without.stderr
    assert "centres eye_left, eye_right on a neutral hold, which this recording does not have" in without.stderr
    with_hold = run(real)
    assert with_hold.returncode == 0, with_hold.stderr
    hold_end = hmdtrack.RecordingReader(str(real)).neutral_hold_end
    assert with_hold.stderr.splitlines()[0] == (f"neutral hold: the recording's, until {hold_end} ns (metadata "
                                                "neutral_hold_end_ns), the reference of eye_left, eye_right")
    assert "centres" not in with_hold.stderr
    negative = subprocess.run([sys.executable, "-m", "hmdtrack", "run", "--recording", str(real), "--model",
                               str(package), "--neutral-hold", "-1"], capture_output=True, text=True)
    assert negative.returncode == 2 and "--neutral-hold must not be negative, got -1" in negative.stderr


def test_translate_encodes_a_referenced_session_with_its_hold(held, referenced, tmp_path):
    import cv2
    from hmdtrack_models import translate as translation

    real, _ = held
    ckpt, _ = referenced
    calls = []
    model, _, _ = load_checkpoint(ckpt)
    original = type(model.encoder).session_inputs

    def spy(self, H, neutral=None):
        calls.append(neutral)
        return original(self, H, neutral)

    type(model.encoder).session_inputs = spy
    try:
        grid = translation.translate(ckpt, real, tmp_path / "grid.png", frames=2)
    finally:
        type(model.encoder).session_inputs = original
    assert cv2.imread(str(grid), cv2.IMREAD_GRAYSCALE) is not None
    assert len(calls) == 1 and calls[0] is not None and int(calls[0].sum()) == 5  # the recording's hold


def test_a_new_hold_replaces_the_reference_and_a_reset_forgets_it_in_every_runtime(held, referenced):
    import onnxruntime

    real, _ = held
    ckpt, package = referenced
    model, config, _ = load_checkpoint(ckpt)
    data = load_recordings([str(real)], config.inputs())
    n = len(data)
    mask = np.zeros(n, bool)
    mask[[1, 2, 6, 7, 8, 15]] = True  # three holds, the last of one frame
    H = {r: torch.from_numpy(data.inputs[r]) for r in ROLES}
    with torch.no_grad():
        want = model.encoder.encode_session(H, neutral=torch.from_numpy(mask))[0].numpy()
        once = model.encoder.encode_session(H, neutral=torch.from_numpy(mask & (np.arange(n) < 3)))[0].numpy()
    assert np.abs(want[9:] - once[9:]).max() > 1e-3  # the second hold changed the reference
    frames = [tuple(data.inputs[r][i, 0] for r in ROLES) for i in range(n)]
    encoder = hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(package)), intra_op_threads=1)
    got = []
    for i, f in enumerate(frames):
        encoder.neutral_hold = bool(mask[i])
        got.append(encoder.run(*f)[0])
    assert encoder.reference_frames == 1  # the last hold's
    assert np.abs(np.stack(got) - want).max() <= 1e-4
    manifest = json.loads((package / "manifest.json").read_text())
    graph = onnxruntime.InferenceSession(str(package / "encoder.onnx"), providers=["CPUExecutionProvider"])
    stats = SessionStatistics(manifest["session"], {r: (1, 1, *data.inputs[r].shape[2:]) for r in ROLES})
    mus = []
    for i in range(n):
        run = graph.run(["mu_y", *stats.outputs], {**{r: data.inputs[r][i:i + 1] for r in ROLES}, **stats.feed()})
        stats.add(run[1:], neutral=bool(mask[i]))
        mus.append(run[0][0])
    assert np.abs(np.stack(mus) - want).max() <= 1e-4
    # A reset in the middle of a hold: the frames after it are a new session that opens with a hold.
    k = 7
    with torch.no_grad():
        fresh = model.encoder.encode_session({r: H[r][k:] for r in ROLES}, neutral=torch.from_numpy(mask[k:]))[0]
    encoder = hmdtrack.Encoder(hmdtrack.ModelPackage.load(str(package)), intra_op_threads=1)
    after = []
    for i, f in enumerate(frames):
        encoder.neutral_hold = bool(mask[i])
        if i == k:
            encoder.reset_session()
            assert encoder.reference_frames == 0 and encoder.neutral_hold  # the hold flag is the integrator's
        out = encoder.run(*f)[0]
        if i >= k:
            after.append(out)
    assert np.abs(np.stack(after) - fresh.numpy()).max() <= 1e-4
    # A manifest whose reference block is null is one without it.
    null = SessionStatistics({**manifest["session"], "reference": None}, {r: (1, 1, 4, 4) for r in ROLES})
    assert list(null.reference) == []


def test_a_median_centred_camera_is_centred_on_the_running_median_in_training_and_scoring(held, tmp_path):
    """`--session-median` (an experiment, models/README.md session 27): training centres the camera on its
    recording's per-pixel median of h, scoring on the median of the frames so far; export refuses it."""
    g = torch.Generator().manual_seed(1)
    h = torch.randn(7, 1, 2, 3, generator=g, dtype=torch.float64)
    x = causal_session_standardize(h, 0.1, median=True)
    n = torch.arange(1, 8, dtype=h.dtype).view(-1, 1, 1, 1)
    m, q = torch.cumsum(h, 0) / n, torch.cumsum(h * h, 0) / n
    for t in range(7):  # by hand: the lower middle of the sorted values so far, as torch.median takes
        centre = torch.sort(h[:t + 1], dim=0).values[t // 2]
        assert torch.allclose(x[t], (h[t] - centre) / session_spread(m[t:t + 1], q[t:t + 1], 0.1)[0]), t
    real, syn = held
    config = TrainConfig(real=[str(real)], synthetic=[str(syn)], out=str(tmp_path / "t"), steps=2, batch=4,
                         input_size=32, base_width=4, decoder_width=8, checkpoint_every=2, threads=1, highpass_sigma=2,
                         session_normalization=True, session_reference=EYES, session_median=["mouth"])
    model = build_model(config)
    data = load_recordings([str(syn), str(real)], config.inputs())
    stats = _session_statistics(model.encoder, data)
    with torch.no_grad():
        for k in range(2):
            h = model.encoder.input_transform(torch.from_numpy(data.inputs["mouth"][data.recording == k]), "mouth")
            assert torch.equal(stats["mouth"][0][k], h.median(dim=0, keepdim=True).values[0])
            assert not torch.allclose(stats["mouth"][0][k], h.mean(0))
        one = {r: torch.from_numpy(data.inputs[r][data.recording == 1]) for r in ROLES}
        inputs = model.encoder.session_inputs(one, torch.from_numpy(data.neutral[data.recording == 1]))
        assert torch.allclose(inputs["mouth"], causal_session_standardize(
            model.encoder.input_transform(one["mouth"], "mouth"), model.encoder.session_floor, median=True))
    ckpt = train(config, progress=False)
    assert load_checkpoint(ckpt)[0].encoder.session_median == ("mouth",)
    with pytest.raises(ValueError, match=r"centres mouth on the session.s median .* keeps no running median"):
        export_checkpoint(ckpt, tmp_path / "pkg", "median")
    with pytest.raises(ValueError, match="on its session's neutral hold .* or on its median .* not both"):
        train(TrainConfig(synthetic=[str(syn)], out=str(tmp_path / "u"), baseline=True, session_normalization=True,
                          session_reference=["mouth"], session_median=["mouth"]), progress=False)
    with pytest.raises(ValueError, match="--session-median needs --session-normalization"):
        train(TrainConfig(synthetic=[str(syn)], out=str(tmp_path / "v"), baseline=True, session_median=["mouth"]),
              progress=False)

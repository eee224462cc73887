# SPDX-License-Identifier: Apache-2.0
"""Training, resume, export from a checkpoint, evaluation through the C++ runtime, DDP."""

from __future__ import annotations

import csv
import json
import socket
import subprocess
import sys
from dataclasses import asdict

import numpy as np
import pytest

torch = pytest.importorskip("torch")
threadpoolctl = pytest.importorskip("threadpoolctl")

import hmdtrack  # noqa: E402
from hmdtrack_models import train as train_module  # noqa: E402
from hmdtrack_models.data import load_recordings  # noqa: E402
from hmdtrack_models.evaluate import scores  # noqa: E402
from hmdtrack_models.export import export_checkpoint  # noqa: E402
from hmdtrack_models.train import TrainConfig, load_checkpoint, train  # noqa: E402
from repo_scripts import script  # noqa: E402


def worst_mu_difference(package, model, frames) -> float:
    """max |mu_y| difference between ONNX Runtime through the C++ core and PyTorch over `frames`."""
    encoder = hmdtrack.Encoder(package, intra_op_threads=1)
    worst = 0.0
    for frame in frames:
        x = frame["inputs"]
        mu, _ = encoder.run(x["mouth"], x["eye_left"], x["eye_right"])
        with torch.no_grad():
            t_mu, _ = model.encoder(*(torch.from_numpy(x[r])[None, None] for r in hmdtrack.ROLES))
        worst = max(worst, float(np.abs(mu - t_mu.numpy()[0]).max()))
    return worst


def config(tmp_path, real_recording, synthetic_recording, name="t", **kw):
    args = {"real": [str(real_recording)], "synthetic": [str(synthetic_recording)], "out": str(tmp_path / name),
            "steps": 4, "batch": 4, "input_size": 32, "base_width": 4, "decoder_width": 8, "checkpoint_every": 2,
            "threads": 1}
    args.update(kw)
    return TrainConfig(**args)


def losses(out):
    with open(out / "metrics.csv") as f:
        return [float(row["loss"]) for row in csv.DictReader(f)]


def test_resume_continues_the_same_run(tmp_path, real_recording, synthetic_recording):
    straight = config(tmp_path, real_recording, synthetic_recording, "straight", steps=6)
    train(straight, progress=False)
    first = config(tmp_path, real_recording, synthetic_recording, "resumed", steps=3)
    train(first, progress=False)
    second = config(tmp_path, real_recording, synthetic_recording, "resumed", steps=6)
    train(second, resume=True, progress=False)
    a, b = losses(tmp_path / "straight"), losses(tmp_path / "resumed")
    assert len(a) == len(b) == 6
    np.testing.assert_allclose(a, b, rtol=1e-5)  # same batches, same Adam state, same weights
    _, cfg, step = load_checkpoint(tmp_path / "resumed" / "checkpoint.pt")
    assert step == 6 and cfg.input_size == 32


def test_export_from_a_checkpoint_matches_pytorch(tmp_path, real_recording, synthetic_recording):
    cfg = config(tmp_path, real_recording, synthetic_recording, steps=2)
    ckpt = train(cfg, progress=False)
    package = export_checkpoint(ckpt, tmp_path / "pkg", "test")
    p = hmdtrack.ModelPackage.load(str(package))
    assert p.trained and "2 steps" in p.description
    model, _, _ = load_checkpoint(ckpt)
    frames = list(hmdtrack.HeadsetFrames(str(real_recording), p.inputs))[:8]  # real fixture frames
    assert worst_mu_difference(p, model, frames) <= 1e-4


def test_eye_input_size_trains_exports_and_runs_the_eyes_at_their_own_size(tmp_path, real_recording,
                                                                           synthetic_recording):
    cfg = config(tmp_path, real_recording, synthetic_recording, steps=2, eye_input_size=64,
                 session_normalization=True, highpass_sigma=2.0, augment_input_noise=1.0)
    ckpt = train(cfg, progress=False)
    model, loaded, _ = load_checkpoint(ckpt)
    assert loaded.input_sizes() == {"mouth": (32, 32), "eye_left": (64, 64), "eye_right": (64, 64)}
    assert {r: (b.height, b.width) for r, b in model.decoder.branches.items()} == loaded.input_sizes()
    package = export_checkpoint(ckpt, tmp_path / "pkg", "test")
    p = hmdtrack.ModelPackage.load(str(package))
    assert {i["role"]: (i["height"], i["width"]) for i in p.inputs} == loaded.input_sizes()
    assert "32x32 mouth and 64x64 eye inputs" in p.description
    # The C++ runtime preprocesses each camera to its own size and keeps each one's session statistics.
    frames = list(hmdtrack.HeadsetFrames(str(real_recording), p.inputs))[:8]
    assert frames[0]["inputs"]["mouth"].shape == (32, 32) and frames[0]["inputs"]["eye_left"].shape == (64, 64)
    encoder = hmdtrack.Encoder(p, intra_op_threads=1)
    mu = np.stack([encoder.run(*(f["inputs"][r] for r in hmdtrack.ROLES))[0] for f in frames])
    with torch.no_grad():
        t_mu, _ = model.encoder.encode_session({r: torch.from_numpy(np.stack([f["inputs"][r] for f in frames]))[:, None]
                                                for r in hmdtrack.ROLES})
    assert np.abs(mu - t_mu.numpy()).max() <= 1e-4
    with pytest.raises(ValueError, match="--decoder-pool must be a positive divisor of the 32 and 64-pixel inputs"):
        train(config(tmp_path, real_recording, synthetic_recording, "bad", eye_input_size=64, decoder_pool=3),
              progress=False)
    for sizes in ({"input_size": 0}, {"eye_input_size": -1}):
        with pytest.raises(ValueError, match="--input-size must be positive and --eye-input-size positive or 0"):
            train(config(tmp_path, real_recording, synthetic_recording, "bad", **sizes), progress=False)
    assert not (tmp_path / "bad").exists()  # refused before anything is written


def test_int8_export_stays_close_to_pytorch(tmp_path, real_recording, synthetic_recording):
    cfg = config(tmp_path, real_recording, synthetic_recording, steps=30, input_size=64, base_width=8)
    ckpt = train(cfg, progress=False)
    package = export_checkpoint(ckpt, tmp_path / "pkg", "test", int8_calibration=real_recording)
    p = hmdtrack.ModelPackage.load(str(package))
    assert p.encoder_path(int8=True).name == "encoder_int8.onnx"
    # Every calibration method was tried, judged on frames it was not measured on, and the nearest kept.
    made = json.loads((package / "manifest.json").read_text())["producer"]["int8"]
    errors = made["relative_rms_error_of_mu_y"]
    assert set(errors) == {"min-max", "99.999th percentile", "99.99th percentile"}
    assert made["activations"] == f"uint8, per tensor, {min(errors, key=errors.get)}"
    assert made["calibration_frames"] + made["judged_on_frames"] == 52  # the fixture's headset frames
    # The recording by its name and headset, not a path on the exporting machine.
    assert (made["calibration_recording"], made["calibration_headset"]) == (
        real_recording.name, hmdtrack.RecordingReader(str(real_recording)).info.headset_id)
    # And the file kept is the one so judged: its error on the judging frames (every other one, from the
    # second) against the float encoder is the smallest recorded.
    import onnxruntime

    def mu_of(name):
        graph = onnxruntime.InferenceSession(str(package / name), providers=["CPUExecutionProvider"])
        return np.concatenate([graph.run(["mu_y"], {i["name"]: f["inputs"][i["role"]][None, None] for i in p.inputs})[0]
                               for f in list(hmdtrack.HeadsetFrames(str(real_recording), p.inputs))[1::2]])

    floating, quantized = mu_of("encoder.onnx"), mu_of("encoder_int8.onnx")
    kept = np.sqrt(np.mean((quantized - floating) ** 2) / np.mean((floating - floating.mean(0)) ** 2))
    assert kept == pytest.approx(min(errors.values()), abs=1e-4)
    int8 = hmdtrack.Encoder(p, intra_op_threads=1, int8=True)
    model, _, _ = load_checkpoint(ckpt)
    got, want = [], []
    for frame in hmdtrack.HeadsetFrames(str(real_recording), p.inputs):
        x = frame["inputs"]
        got.append(int8.run(x["mouth"], x["eye_left"], x["eye_right"])[0])
        with torch.no_grad():
            want.append(model.encoder(*(torch.from_numpy(x[r])[None, None] for r in hmdtrack.ROLES))[0].numpy()[0])
    got, want = np.array(got), np.array(want)
    # The bound for int8: the RMS error of mu_y below 6 % of mu_y's RMS, no element off by more than
    # 0.02, and correlation above 0.998. Measured 1.3 %, 0.0026, 0.99991 in session 5 and 3.8 %, 0.0093,
    # 0.99927 on session 8's machine (the same code and pins: this 30-step model's weights follow the
    # machine's numeric libraries, and its int8 error with them). How int8 changes z on a trained model
    # is measured in models/README.md.
    err = got - want
    assert np.sqrt(np.mean(err ** 2)) < 0.06 * np.sqrt(np.mean(want ** 2))
    assert np.abs(err).max() <= 0.02
    assert np.corrcoef(got.ravel(), want.ravel())[0, 1] > 0.998
    with pytest.raises(hmdtrack.Error, match="real-domain"):
        export_checkpoint(ckpt, tmp_path / "pkg2", "test", int8_calibration=synthetic_recording)


def test_int8_kernels_compute_what_the_quantized_graph_says(tmp_path, real_recording, default_model):
    # The shipped default's float encoder (trained: its activations and weights are what saturation needs)
    # quantized anew on the real fixture frames. ONNX Runtime with its graph optimizations fuses each
    # DequantizeLinear -> Conv -> QuantizeLinear into an integer kernel; without them it computes the same
    # QDQ graph in float. On x86 without VNNI, 8-bit weights saturated the integer kernels' int16 pair
    # sums: measured here (AVX2) 0.16 of mu_y's spread apart, and 0.020 with 7-bit weights (the rest is
    # the requantizations' rounding, a step here and there). On a VNNI or ARM CPU both would pass.
    import onnxruntime as ort
    from hmdtrack_models.export import quantize_int8, with_session_statistics

    manifest = json.loads((default_model / "manifest.json").read_text())
    out = tmp_path / "int8.onnx"
    made = quantize_int8(default_model / "encoder.onnx", out, manifest["inputs"], real_recording,
                         session=manifest["session"])
    assert made["weights"] == "int8 in 7 bits (reduce_range), per channel"
    p = hmdtrack.ModelPackage.load(str(default_model))
    feeds = with_session_statistics(default_model / "encoder.onnx",
                                    [{i["name"]: f["inputs"][i["role"]][None, None] for i in p.inputs}
                                     for f in hmdtrack.HeadsetFrames(str(real_recording), p.inputs)],
                                    manifest["session"], {i["role"]: i["name"] for i in p.inputs})

    def mu_y(level):
        options = ort.SessionOptions()
        options.graph_optimization_level = level
        graph = ort.InferenceSession(str(out), options, providers=["CPUExecutionProvider"])
        return np.concatenate([graph.run(["mu_y"], feed)[0] for feed in feeds])

    kernels, graph = mu_y(ort.GraphOptimizationLevel.ORT_ENABLE_ALL), mu_y(ort.GraphOptimizationLevel.ORT_DISABLE_ALL)
    spread = np.sqrt(np.mean((graph - graph.mean(0)) ** 2))
    assert np.sqrt(np.mean((kernels - graph) ** 2)) < 0.05 * spread


def test_clip_grad_norm_bounds_the_gradients_each_step_takes(tmp_path, real_recording, synthetic_recording,
                                                           monkeypatch):
    norms = []
    step = torch.optim.Adam.step

    def recorded(self, *args, **kwargs):  # the gradients' total norm as the optimizer gets them
        grads = [p.grad for group in self.param_groups for p in group["params"] if p.grad is not None]
        norms.append(float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))))
        return step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", recorded)
    train(config(tmp_path, real_recording, synthetic_recording, "free", steps=3), progress=False)
    free, norms[:] = list(norms), []
    assert min(free) > 1.0  # the eq. 9 sums of a batch of 4: gradients far above the bound below
    train(config(tmp_path, real_recording, synthetic_recording, "clipped", steps=3, clip_grad_norm=1.0),
          progress=False)
    assert len(norms) == 3 and max(norms) == pytest.approx(1.0, rel=1e-4)
    with pytest.raises(ValueError, match="--clip-grad-norm must be at least 0"):
        train(config(tmp_path, real_recording, synthetic_recording, "bad", clip_grad_norm=-1.0), progress=False)


def test_regressor_works_on_standardized_z(tmp_path, real_recording, synthetic_recording):
    ckpt = train(config(tmp_path, real_recording, synthetic_recording, steps=1, lr=1e-12), progress=False)
    model, _, _ = load_checkpoint(ckpt)
    _, _, z = hmdtrack.RecordingReader(str(synthetic_recording)).read_groundtruth("z")
    np.testing.assert_allclose(model.z_mean.numpy(), z.mean(axis=0), atol=1e-4)
    np.testing.assert_allclose(model.z_scale.numpy(), z.std(axis=0), rtol=1e-4)
    # The package's (A, b) fold the standardization in: A y + b equals the model's own regression.
    y = torch.randn(5, model.encoder.latent_dim, dtype=torch.float64)
    A, b = (t.double() for t in model.regressor())
    with torch.no_grad():
        expected = model.double().regress(y)
    torch.testing.assert_close(y @ A.T + b, expected)


def test_training_measures_each_modalitys_pixel_statistics(tmp_path, real_recording, synthetic_recording):
    # Without augmentation the statistics are those of the frames as recorded (with it, as it moves them).
    cfg = config(tmp_path, real_recording, synthetic_recording, steps=1, lr=1e-12, augment=False)
    model, _, _ = load_checkpoint(train(cfg, progress=False))
    moved, _, _ = load_checkpoint(train(config(tmp_path, real_recording, synthetic_recording, "moved", steps=1,
                                               lr=1e-12), progress=False))
    spec = cfg.inputs()
    for k, recording in enumerate((synthetic_recording, real_recording)):  # R = 0, 1
        x = np.stack([f["inputs"]["mouth"] for f in hmdtrack.HeadsetFrames(str(recording), spec)])[:, None]
        np.testing.assert_allclose(model.encoder.pixel_mean_mouth[k].numpy(), x.mean(axis=0), atol=1e-5)
        np.testing.assert_allclose(model.encoder.pixel_spread_mouth[k].numpy(), np.sqrt(x.var(axis=0) + 0.1 ** 2),
                                   atol=1e-5)
        # Moved frames spread more: pixels at the face's edge are face in some and background in others.
        assert float(moved.encoder.pixel_spread_mouth[k].mean()) > float(model.encoder.pixel_spread_mouth[k].mean())
    # The IR hot spot: the real images differ from the rendered ones by far more than the floor.
    assert np.abs(model.encoder.pixel_mean_mouth[1] - model.encoder.pixel_mean_mouth[0]).mean() > 0.1


def test_highpass_model_exports_and_measures_statistics_of_what_it_sees(tmp_path, real_recording,
                                                                       synthetic_recording):
    cfg = config(tmp_path, real_recording, synthetic_recording, steps=1, lr=1e-12, augment=False,
                 highpass_sigma=2.0, contrast_sigma=3.0)
    ckpt = train(cfg, progress=False)
    model, loaded, _ = load_checkpoint(ckpt)
    assert loaded.highpass_sigma == 2.0 and model.encoder.highpass_sigma == 2.0
    assert loaded.contrast_sigma == 3.0 and model.encoder.contrast_sigma == 3.0
    frames = list(hmdtrack.HeadsetFrames(str(real_recording), cfg.inputs()))
    x = torch.from_numpy(np.stack([f["inputs"]["mouth"] for f in frames])[:, None])
    with torch.no_grad():
        seen = model.encoder.input_transform(x).numpy()
    np.testing.assert_allclose(model.encoder.pixel_mean_mouth[1].numpy(), seen.mean(axis=0), atol=1e-5)
    # The package's encoder does the log high-pass and the local contrast itself: ONNX Runtime through
    # the C++ core matches.
    p = hmdtrack.ModelPackage.load(str(export_checkpoint(ckpt, tmp_path / "pkg", "test")))
    assert worst_mu_difference(p, model, frames[:8]) <= 1e-4


def blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpoolctl.threadpool_info() if pool["user_api"] == "blas"]


def test_threads_bound_torch_and_its_blas_while_training(tmp_path, real_recording, synthetic_recording, monkeypatch):
    # torch.set_num_threads alone leaves OpenBLAS's pool at one thread per CPU (Debian's torch).
    assert blas_threads(), "no BLAS library is loaded: nothing here would be limited"
    torch_before, blas_before = torch.get_num_threads(), blas_threads()
    seen = []

    def record(*args):
        seen.append((torch.get_num_threads(), blas_threads()))
        return tmp_path / "none"

    monkeypatch.setattr(train_module, "_train", record)
    for threads in (1, 3):
        train(config(tmp_path, real_recording, synthetic_recording, threads=threads), progress=False)
    (torch_one, blas_one), (torch_three, blas_three) = seen
    assert torch_one == 1 and blas_one == [1] * len(blas_before)
    # A pool goes up to its library's own maximum at most (a library built for fewer threads keeps fewer).
    assert torch_three == 3 and max(blas_three) == 3 and all(n <= 3 for n in blas_three)
    assert (torch.get_num_threads(), blas_threads()) == (torch_before, blas_before)  # given back after


def test_baseline_trains_without_real_frames(tmp_path, real_recording, synthetic_recording):
    cfg = config(tmp_path, real_recording, synthetic_recording, real=[], baseline=True, steps=2)
    model, _, _ = load_checkpoint(train(cfg, progress=False))
    assert len(losses(tmp_path / "t")) == 2
    # It has never seen a real frame: it standardizes them as it does its synthetic ones.
    for role in hmdtrack.ROLES:
        for name in ("pixel_mean_", "pixel_spread_"):
            buf = getattr(model.encoder, name + role)
            torch.testing.assert_close(buf[1], buf[0])
    with pytest.raises(ValueError, match="needs --real"):
        train(config(tmp_path, real_recording, synthetic_recording, "x", real=[]), progress=False)


def test_labelled_real_fits_the_baseline_to_the_real_frames_own_z(tmp_path, real_recording, synthetic_recording):
    cfg = config(tmp_path, real_recording, synthetic_recording, "labelled", synthetic=[], baseline=True,
                 labelled_real=True, steps=2)
    model, loaded, _ = load_checkpoint(train(cfg, progress=False))
    assert loaded.labelled_real
    # A's standardization of z is that of the real recording's ground truth, and its term is trained.
    z = load_recordings([real_recording], loaded.inputs()).z
    torch.testing.assert_close(model.z_mean, torch.from_numpy(np.nanmean(z, axis=0)), atol=1e-4, rtol=0)
    with open(tmp_path / "labelled" / "metrics.csv") as f:
        assert all(float(row["A"]) > 0 for row in csv.DictReader(f))
    for wrong in ({"baseline": False}, {"synthetic": [str(synthetic_recording)]}, {"real": []}):
        with pytest.raises(ValueError, match="--labelled-real trains the --baseline on --real recordings alone"):
            train(TrainConfig(**{**asdict(cfg), **wrong, "out": str(tmp_path / "bad")}), progress=False)
    assert not (tmp_path / "bad").exists()


def test_scores_against_hand_computed_values():
    truth = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]])  # Var per dim: 8/3, 8/3
    pred = truth + np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 2.0]])  # MSE: 2/3, 4/3
    s = scores(truth, pred)
    assert s["nmse"] == pytest.approx(((2 / 3) / (8 / 3) + (4 / 3) / (8 / 3)) / 2)
    assert s["r2"] == pytest.approx(1 - s["nmse"])
    assert s["per_dim_r2_median"] == pytest.approx(1 - (0.25 + 0.5) / 2)
    assert scores(truth, truth)["r2"] == 1.0


def test_eval_json_through_the_runtime(real_recording, default_model):
    p = subprocess.run([sys.executable, "-m", "hmdtrack", "eval", "--model", str(default_model), "--recording",
                        str(real_recording), "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)  # exactly one JSON object on stdout
    assert set(report) >= {"recording", "frames", "models"}
    assert report["frames"] == 52
    (m,) = report["models"]
    assert set(m) >= {"path", "nmse", "r2", "per_dim_r2_median"}
    assert m["r2"] == pytest.approx(1 - m["nmse"])
    assert m["nmse"] >= 0 and m["r2"] <= 1 and np.isfinite(m["per_dim_r2_median"])


def test_eval_says_when_the_ground_truth_is_there_but_not_listed(real_recording, default_model, tmp_path):
    from conftest import copy_tree

    rec = copy_tree(real_recording, tmp_path / "rec")
    yaml = rec / "hmdtrack.yaml"
    yaml.write_text(yaml.read_text().replace("z.csv, ", "").replace(", z.csv", "").replace("z.csv", ""))
    p = subprocess.run([sys.executable, "-m", "hmdtrack", "eval", "--model", str(default_model), "--recording",
                        str(rec)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 1
    assert "no groundtruth/z.csv to evaluate against (the file is there, but hmdtrack.yaml's groundtruth does not " \
           "list it)" in p.stderr, p.stderr


def test_eval_over_several_recordings_averages_each_models_scores(real_recording, synthetic_recording,
                                                                   default_model):
    def run(*recordings):
        p = subprocess.run([sys.executable, "-m", "hmdtrack", "eval", "--model", str(default_model), "--int8",
                            "--recording", *map(str, recordings), "--json"], capture_output=True, text=True,
                           timeout=300)
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout)

    alone = [run(r) for r in (real_recording, synthetic_recording)]
    both = run(real_recording, synthetic_recording)
    assert [r["recording"] for r in both["recordings"]] == [str(real_recording), str(synthetic_recording)]
    assert both["frames"] == sum(a["frames"] for a in alone)
    assert [m["encoder"] for m in both["models"]] == ["float", "int8"]
    for k, m in enumerate(both["models"]):
        per = [a["models"][k] for a in alone]
        assert m["r2_by_recording"] == pytest.approx([p["r2"] for p in per], abs=1e-12)
        for key in ("nmse", "r2", "per_dim_r2_median"):
            assert m[key] == pytest.approx(np.mean([p[key] for p in per]), abs=1e-12)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("mode", [[], ["--baseline"]], ids=["vae", "baseline"])
def test_ddp_with_two_cpu_processes(tmp_path, real_recording, synthetic_recording, mode):
    out = tmp_path / "ddp"
    # --redirects/--tee 1: torch 1.13's torchrun cannot parse its own default "0" on Python 3.11 (train.py).
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--redirects", "1", "--tee", "1",
           "--master_addr", "127.0.0.1",
           "--master_port", str(free_port()), "-m", "hmdtrack", "train",
           *([] if mode else ["--real", str(real_recording)]), "--synthetic", str(synthetic_recording),
           "--out", str(out), "--steps", "3", "--batch", "4",
           "--input-size", "32", "--base-width", "4", "--decoder-width", "8", "--threads", "1", "--quiet", *mode]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert len(losses(out)) == 3
    _, _, step = load_checkpoint(out / "checkpoint.pt")
    assert step == 3


def test_translate_writes_the_grid(tmp_path, real_recording, synthetic_recording):
    import cv2
    from hmdtrack_models.translate import TILE, translate

    ckpt = train(config(tmp_path, real_recording, synthetic_recording, steps=2), progress=False)
    out = translate(ckpt, real_recording, tmp_path / "grid.png", frames=3)
    grid = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    # Three roles across; per frame three rows (input, as itself, as the other modality) and a gap.
    assert grid.shape[1] == 3 * TILE and grid.shape[0] == 54 + 3 * (3 * TILE) + 2 * 4
    # With the log high-pass the rows show what the encoder sees, each camera over its inputs' range.
    hp = train(config(tmp_path, real_recording, synthetic_recording, "hp", steps=2, highpass_sigma=2.0),
               progress=False)
    grid = cv2.imread(str(translate(hp, real_recording, tmp_path / "hp.png", frames=2)), cv2.IMREAD_GRAYSCALE)
    inputs = grid[54:54 + TILE]
    assert grid.shape == (54 + 2 * (3 * TILE) + 4, 3 * TILE) and inputs.min() < 30 and inputs.max() > 225
    # A decoder that draws block means (--decoder-pool) is shown at its own resolution, tiled alike.
    pooled = train(config(tmp_path, real_recording, synthetic_recording, "pool", steps=1, decoder_pool=2),
                   progress=False)
    grid = cv2.imread(str(translate(pooled, real_recording, tmp_path / "pool.png", frames=2)), cv2.IMREAD_GRAYSCALE)
    assert grid.shape == (54 + 2 * (3 * TILE) + 4, 3 * TILE)
    baseline = train(config(tmp_path, real_recording, synthetic_recording, "b", real=[], baseline=True, steps=1),
                     progress=False)
    with pytest.raises(hmdtrack.Error, match="no decoder"):
        translate(baseline, real_recording, tmp_path / "x.png")


def test_lambda_a_and_lambda_y_weigh_their_terms(tmp_path, real_recording, synthetic_recording):
    for lam_a, lam_y in ((0.1, 0.1), (5.0, 2.0)):
        name = f"lam{lam_a}-{lam_y}"
        train(config(tmp_path, real_recording, synthetic_recording, name, steps=2, lambda_a=lam_a, lambda_y=lam_y),
              progress=False)
        with open(tmp_path / name / "metrics.csv") as f:
            for row in csv.DictReader(f):
                H, A, KL = (float(row[k]) for k in ("H", "A", "KL"))
                assert float(row["loss"]) == pytest.approx(H + lam_a * A + lam_y * KL, rel=1e-4)


def test_cosine_schedule_decays_to_zero_and_resumes_where_it_stopped(tmp_path, monkeypatch, real_recording,
                                                                     synthetic_recording):
    import shutil
    from dataclasses import replace

    import hmdtrack_models.train as train_module
    from hmdtrack_models.train import learning_rate

    cfg = config(tmp_path, real_recording, synthetic_recording, steps=4, lr=1e-3, lr_schedule="cosine")
    rates = [learning_rate(cfg, s) for s in range(5)]
    assert rates[0] == pytest.approx(1e-3) and rates[2] == pytest.approx(5e-4)
    assert rates[4] == pytest.approx(0, abs=1e-12)
    assert all(a > b for a, b in zip(rates, rates[1:]))
    assert learning_rate(replace(cfg, lr_schedule="constant"), 3) == 1e-3
    # The optimizer runs at the schedule's rate: a run stopped after its step-2 checkpoint and resumed
    # matches the uninterrupted one (the step-2 checkpoint is kept aside as a crash would leave it).
    saved = train_module._save

    def keep_step_2(path, model, optimizer, step, config):
        saved(path, model, optimizer, step, config)
        if step == 2:
            (tmp_path / "part").mkdir()
            shutil.copy(path, tmp_path / "part" / path.name)

    monkeypatch.setattr(train_module, "_save", keep_step_2)
    whole, _, _ = load_checkpoint(train(cfg, progress=False))
    monkeypatch.setattr(train_module, "_save", saved)
    part, _, _ = load_checkpoint(train(replace(cfg, out=str(tmp_path / "part")), resume=True, progress=False))
    for (name, a), b in zip(whole.state_dict().items(), part.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)
    flat, _, _ = load_checkpoint(train(replace(cfg, out=str(tmp_path / "flat"), lr_schedule="constant"),
                                       progress=False))
    assert not torch.equal(flat.A.weight, whole.A.weight)  # the schedule reached the optimizer
    with pytest.raises(ValueError, match="--lr-schedule must be one of constant, cosine"):
        train(replace(cfg, lr_schedule="step"), progress=False)


def test_decoder_target_highpass_reconstructs_the_log_highpass_before_local_contrast(tmp_path, real_recording,
                                                                                     synthetic_recording):
    from dataclasses import replace

    from hmdtrack_models.train import _seen
    from hmdtrack_models.vae import augment

    cfg = config(tmp_path, real_recording, synthetic_recording, steps=2, augment=False, highpass_sigma=2.0,
                 contrast_sigma=3.0, decoder_target="highpass")
    model, _, _ = load_checkpoint(train(cfg, progress=False))
    x = torch.from_numpy(np.stack([f["inputs"]["mouth"] for f in
                                   hmdtrack.HeadsetFrames(str(real_recording), cfg.inputs())])[:, None])
    enc = model.encoder
    with torch.no_grad():
        hp = enc.log_highpass(x)
        inputs, targets = _seen(enc, {"mouth": x}, torch.Generator().manual_seed(0), cfg)
    torch.testing.assert_close(inputs["mouth"], enc.local_contrast(hp))
    torch.testing.assert_close(targets["mouth"], hp)
    # D's target statistics are the high-pass's, the encoder's those of its contrast-normalized input.
    np.testing.assert_allclose(model.target_mean_mouth[1].numpy(), hp.mean(0).numpy(), atol=1e-5)
    np.testing.assert_allclose(enc.pixel_mean_mouth[1].numpy(), enc.local_contrast(hp).mean(0).numpy(), atol=1e-5)
    # Augmented, the target moves with the input: the same warp and gain on both channels.
    moved_in, moved_target = _seen(enc, {"mouth": x}, torch.Generator().manual_seed(1), replace(cfg, augment=True))
    assert (moved_target["mouth"] - hp).abs().max() > 0.1
    again = augment(torch.cat([enc.local_contrast(hp), hp], 1), torch.Generator().manual_seed(1), highpassed=True)
    torch.testing.assert_close(moved_in["mouth"], again[:, :1])
    torch.testing.assert_close(moved_target["mouth"], again[:, 1:])
    with pytest.raises(ValueError, match="--decoder-target highpass needs --contrast-sigma"):
        train(replace(cfg, contrast_sigma=0.0), progress=False)


def test_decoder_target_clean_is_the_input_without_the_photometric_augmentation(tmp_path, real_recording,
                                                                               synthetic_recording):
    from dataclasses import replace

    from hmdtrack_models.train import _seen
    from hmdtrack_models.vae import illumination

    cfg = config(tmp_path, real_recording, synthetic_recording, steps=2, highpass_sigma=2.0, augment_light=1.0,
                 decoder_target="clean")
    model, _, _ = load_checkpoint(train(cfg, progress=False))
    assert hasattr(model, "target_mean_mouth")  # D's targets have statistics of their own
    x = torch.from_numpy(np.stack([f["inputs"]["mouth"] for f in
                                   hmdtrack.HeadsetFrames(str(real_recording), cfg.inputs())])[:, None])
    enc = model.encoder
    # Without the geometric augmentation: the input is the frame lit anew, the target the frame as it was.
    still = replace(cfg, augment_shift=0.0, augment_scale=0.0, augment_rotation=0.0, augment_gain=0.0)
    with torch.no_grad():
        inputs, targets = _seen(enc, {"mouth": x}, torch.Generator().manual_seed(5), still)
        lit = illumination(x, 1.0, torch.Generator().manual_seed(5))
    torch.testing.assert_close(targets["mouth"], enc.input_transform(x), atol=1e-5, rtol=0)
    torch.testing.assert_close(inputs["mouth"], enc.input_transform(lit), atol=1e-5, rtol=0)
    assert (inputs["mouth"] - targets["mouth"]).abs().max() > 0.05
    # Moved: the encoder's input is what it would be with D reconstructing the input (the same draws),
    # and the target has moved away from the unmoved one.
    moved_in, moved_target = _seen(enc, {"mouth": x}, torch.Generator().manual_seed(6), cfg)
    plain_in, _ = _seen(enc, {"mouth": x}, torch.Generator().manual_seed(6), replace(cfg, decoder_target="input"))
    torch.testing.assert_close(moved_in["mouth"], plain_in["mouth"])
    assert (moved_target["mouth"] - targets["mouth"]).abs().max() > 0.1
    with pytest.raises(ValueError, match="--decoder-target clean needs --augment-light or --augment-noise"):
        train(replace(cfg, augment_light=0.0), progress=False)


def test_decoder_target_intensity_is_the_frame_before_the_input_transform(tmp_path, real_recording,
                                                                         synthetic_recording):
    from dataclasses import replace

    from hmdtrack_models.train import _seen
    from hmdtrack_models.vae import augment

    cfg = config(tmp_path, real_recording, synthetic_recording, steps=2, augment=False, highpass_sigma=2.0,
                 decoder_target="intensity")
    model, _, _ = load_checkpoint(train(cfg, progress=False))
    x = torch.from_numpy(np.stack([f["inputs"]["mouth"] for f in
                                   hmdtrack.HeadsetFrames(str(real_recording), cfg.inputs())])[:, None])
    enc = model.encoder
    with torch.no_grad():
        inputs, targets = _seen(enc, {"mouth": x}, torch.Generator().manual_seed(0), cfg)
    p = x * 0.5 + 0.5  # the package's normalization: x = (p - 0.5) / 0.5
    torch.testing.assert_close(inputs["mouth"], enc.input_transform(x))
    torch.testing.assert_close(targets["mouth"], p / 0.5)
    # D's target statistics are the intensities' (real frames here), the encoder's its inputs'.
    np.testing.assert_allclose(model.target_mean_mouth[1].numpy(), (p / 0.5).mean(0).numpy(), atol=1e-5)
    # Augmented, the target moves with the input (one warp and gain for both; black outside the image).
    moved_in, moved_target = _seen(enc, {"mouth": x}, torch.Generator().manual_seed(1), replace(cfg, augment=True))
    again = augment(torch.cat([enc.input_transform(x), p / 0.5], 1), torch.Generator().manual_seed(1),
                    highpassed=True)
    torch.testing.assert_close(moved_in["mouth"], again[:, :1])
    torch.testing.assert_close(moved_target["mouth"], again[:, 1:])
    assert (moved_target["mouth"] - p / 0.5).abs().max() > 0.1


def test_decoder_blur_blurs_what_the_decoder_reconstructs(tmp_path, real_recording, synthetic_recording):
    from hmdtrack_models.train import _seen
    from hmdtrack_models.vae import gaussian_blur

    cfg = config(tmp_path, real_recording, synthetic_recording, steps=2, augment=False, highpass_sigma=2.0,
                 decoder_blur=1.5)
    model, _, _ = load_checkpoint(train(cfg, progress=False))
    x = torch.from_numpy(np.stack([f["inputs"]["mouth"] for f in
                                   hmdtrack.HeadsetFrames(str(real_recording), cfg.inputs())])[:, None])
    with torch.no_grad():
        inputs, targets = _seen(model.encoder, {"mouth": x}, torch.Generator().manual_seed(0), cfg)
        hp = model.encoder.log_highpass(x)
    torch.testing.assert_close(inputs["mouth"], hp)
    torch.testing.assert_close(targets["mouth"], gaussian_blur(hp, 1.5))
    np.testing.assert_allclose(model.target_mean_mouth[1].numpy(), gaussian_blur(hp, 1.5).mean(0).numpy(), atol=1e-5)
    # The blur takes white noise down: the targets' spread is below the inputs' where the sensor's noise is.
    assert float(model.target_spread_mouth[1].mean()) < float(model.encoder.pixel_spread_mouth[1].mean())
    with pytest.raises(ValueError, match="--decoder-blur 11: the blur's radius 33 is not smaller than the 32-pixel"):
        train(TrainConfig(**{**cfg.__dict__, "decoder_blur": 11.0}), progress=False)


def test_decoder_start_and_pool_reach_the_trained_decoder_and_bad_ones_are_refused(tmp_path, real_recording,
                                                                                 synthetic_recording):
    cmd = [sys.executable, "-m", "hmdtrack", "train", "--real", str(real_recording), "--synthetic",
           str(synthetic_recording), "--steps", "1", "--batch", "2", "--input-size", "32", "--base-width", "4",
           "--decoder-width", "8", "--threads", "1", "--quiet"]
    p = subprocess.run([*cmd, "--out", str(tmp_path / "ok"), "--decoder-pool", "2", "--decoder-start", "4"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""  # --quiet: no progress bar and no closing line
    model, cfg, _ = load_checkpoint(tmp_path / "ok" / "checkpoint.pt")
    assert (cfg.decoder_pool, cfg.decoder_start, model.target_pool) == (2, 4, 2)
    branch = model.decoder.branches["mouth"]
    assert branch.start == (4, 4) and (branch.height, branch.width) == (16, 16)  # D draws 16×16 from a 4×4 map
    for flags, message in ((["--decoder-pool", "3"], "--decoder-pool must be a positive divisor of the 32-pixel "
                                                     "input, got 3"),
                           (["--decoder-pool", "4", "--decoder-start", "9"],
                            "--decoder-start must be from 1 to the decoder's 8-pixel output, got 9")):
        p = subprocess.run([*cmd, "--out", str(tmp_path / "bad"), *flags], capture_output=True, text=True, timeout=300)
        assert p.returncode == 2 and message in p.stderr, p.stderr
        assert not (tmp_path / "bad").exists()


def test_augmentation_gain_and_blur_are_set_by_the_command_line_and_change_what_training_sees(
        tmp_path, real_recording, synthetic_recording):
    import json
    import subprocess
    import sys

    runs = {}
    for name, kw in (("plain", {}), ("blur", {"augment_blur": 1.0, "augment_gain": 0.4}),
                     ("blur_again", {"augment_blur": 1.0, "augment_gain": 0.4})):
        train(config(tmp_path, real_recording, synthetic_recording, name, steps=2, **kw), progress=False)
        runs[name] = losses(tmp_path / name)
    assert runs["blur"] == runs["blur_again"]  # deterministic for a seed
    assert runs["blur"] != runs["plain"]  # other images seen
    p = subprocess.run([sys.executable, "-m", "hmdtrack", "train", "--real", str(real_recording), "--synthetic",
                        str(synthetic_recording), "--out", str(tmp_path / "cli"), "--steps", "1", "--batch", "2",
                        "--input-size", "32", "--base-width", "4", "--decoder-width", "8", "--threads", "1",
                        "--augment-blur", "0.5", "--augment-gain", "0.3", "--augment-shift", "0.02",
                        "--augment-scale", "0.03", "--augment-rotation", "2", "--highpass-sigma", "2",
                        "--contrast-sigma", "2", "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    saved = json.loads((tmp_path / "cli" / "config.json").read_text())
    assert saved["augment_blur"] == 0.5 and saved["augment_gain"] == 0.3
    assert (saved["augment_shift"], saved["augment_scale"], saved["augment_rotation"]) == (0.02, 0.03, 2.0)
    assert saved["contrast_sigma"] == 2.0


def test_augmentation_ranges_reach_what_training_sees_and_bad_ones_are_refused(tmp_path, real_recording,
                                                                              synthetic_recording):
    from dataclasses import replace

    from hmdtrack_models.train import _seen, build_model
    from hmdtrack_models.vae import sensor_noise

    cfg = config(tmp_path, real_recording, synthetic_recording, highpass_sigma=2.0)
    encoder = build_model(cfg).encoder
    x = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (4, 1, 32, 32)).astype(np.float32))
    plain = encoder.input_transform(x)
    # Every range at zero: training sees the transformed images as they are (grid_sample at the pixel
    # centres), so the ranges, not constants inside augment(), decide what moves.
    still = replace(cfg, augment_shift=0.0, augment_scale=0.0, augment_rotation=0.0, augment_gain=0.0)
    g = torch.Generator().manual_seed(0)
    torch.testing.assert_close(_seen(encoder, {"mouth": x}, g, still)[0]["mouth"], plain, atol=1e-5, rtol=0)
    moved = replace(still, augment_rotation=10.0)
    assert (_seen(encoder, {"mouth": x}, torch.Generator().manual_seed(0), moved)[0]["mouth"] - plain).abs().max() > 0.1
    # The sensor's noise goes on the intensities, before the input transform (the log high-pass).
    noisy = _seen(encoder, {"mouth": x}, torch.Generator().manual_seed(4), replace(still, augment_noise=1.0))[0]
    want = encoder.input_transform(sensor_noise(x, 1.0, torch.Generator().manual_seed(4)))
    torch.testing.assert_close(noisy["mouth"], want, atol=1e-5, rtol=0)
    assert (noisy["mouth"] - plain).abs().max() > 0.01
    for flag, value, message in (("--augment-scale", "1", "--augment-scale must be at least 0 and below 1, got 1"),
                                 ("--augment-shift", "-0.1", "--augment-shift must be at least 0"),
                                 ("--contrast-sigma", "nan", "--contrast-sigma must be at least 0")):
        p = subprocess.run([sys.executable, "-m", "hmdtrack", "train", "--real", str(real_recording), "--synthetic",
                            str(synthetic_recording), "--out", str(tmp_path / "bad"), "--steps", "1", flag, value,
                            "--quiet"], capture_output=True, text=True, timeout=300)
        assert p.returncode == 2 and message in p.stderr, p.stderr
        assert not (tmp_path / "bad" / "checkpoint.pt").exists()
        assert not (tmp_path / "bad").exists()  # refused before the training folder is made


def test_diagnosis_reports_what_y_holds_and_what_the_decoder_gives_back(tmp_path, real_recording,
                                                                       synthetic_recording):
    diagnose = script("diagnose_vae")
    cfg = config(tmp_path, real_recording, synthetic_recording, highpass_sigma=2.0)
    model, cfg, _ = load_checkpoint(train(cfg, progress=False))
    frames = load_recordings([str(real_recording)], cfg.inputs())
    report = diagnose.code_and_reconstruction(model, cfg, frames, real=True)
    assert 0 <= report["dims_above_sigma"] <= 256 and report["sigma"] > 0 and report["spread"] > 0
    # A decoder that draws each pixel's mean (0 once standardized) is "no better than the mean": 1 exactly;
    # a posterior wider than any spread leaves no dimension above σ.
    model.decoder.forward = lambda y, R: {r: torch.zeros(len(y), 1, 32, 32) for r in hmdtrack.ROLES}
    with torch.no_grad():
        model.encoder.fc_log_sigma.weight.zero_()
        model.encoder.fc_log_sigma.bias.fill_(5.0)  # σ = e^5 ≈ 148
    report = diagnose.code_and_reconstruction(model, cfg, frames, real=True)
    assert report["decoder_error_over_power"] == {r: 1.0 for r in hmdtrack.ROLES}
    assert report["dims_above_sigma"] == 0 and report["sigma"] == pytest.approx(148.4, abs=0.1)
    # The cross-recording ridge map: z a linear function of y is found again on other frames; z unrelated
    # to y is not (r2 at most what chance gives 2,000 frames against 257 unknowns).
    rng = np.random.default_rng(0)
    y_fit, y = rng.normal(size=(2000, 256)), rng.normal(size=(500, 256))
    W = rng.normal(size=(256, 256))
    assert diagnose.ridge_r2(y_fit, y_fit @ W + 3, y, y @ W + 3, diagnose.CROSS_RIDGE) > 0.999
    assert diagnose.ridge_r2(y_fit, rng.normal(size=(2000, 256)), y, rng.normal(size=(500, 256)),
                             diagnose.CROSS_RIDGE) < 0.0
    # Codes that hold z linearly but sit at an offset of their own per recording (a person): one map
    # over all recordings cannot take the offsets out; centered on each recording's mean it can.
    z_each = [rng.normal(size=(300, 8)) for _ in range(6)]
    y_each = [t @ W[:8, :8] + rng.normal(0, 20, size=8) for t in z_each]
    z_new = rng.normal(size=(300, 8))
    y_new = z_new @ W[:8, :8] + rng.normal(0, 20, size=8)
    pooled = diagnose.ridge_r2(np.concatenate(y_each), np.concatenate(z_each), y_new, z_new, diagnose.CROSS_RIDGE)
    assert pooled < 0.5
    # (not 1: the new recording's mean z is not quite the others', which is what the map predicts about)
    assert diagnose.centered_ridge_r2(y_each, z_each, y_new, z_new, diagnose.CROSS_RIDGE) > 0.98
    np.testing.assert_allclose(diagnose.running_mean(np.array([[1.0], [3.0], [8.0]]))[:, 0], [1, 2, 4])


def test_real_batch_sets_the_vaes_mix_of_real_and_synthetic_frames(tmp_path, real_recording, synthetic_recording):
    from dataclasses import replace

    from hmdtrack_models.data import load_recordings
    from hmdtrack_models.train import _batch

    cfg = config(tmp_path, real_recording, synthetic_recording, batch=12)
    data = load_recordings([*cfg.synthetic, *cfg.real], cfg.inputs(), cfg.z_dim)
    syn_idx, real_idx = np.nonzero(~data.real)[0], np.nonzero(data.real)[0]
    for real_batch, want in ((0, 6), (1, 1), (9, 9)):  # 0: half the batch
        picked = _batch(data, syn_idx, real_idx, replace(cfg, real_batch=real_batch), torch.Generator())
        assert picked["real"].sum() == want and len(picked["real"]) == 12
        assert np.isfinite(picked["z"][~picked["real"]]).all()  # the synthetic ones carry their z
    p = subprocess.run([sys.executable, "-m", "hmdtrack", "train", "--real", str(real_recording), "--synthetic",
                        str(synthetic_recording), "--out", str(tmp_path / "bad"), "--steps", "1", "--batch", "8",
                        "--real-batch", "8", "--quiet"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "--real-batch must be from 1 to 7" in p.stderr, p.stderr
    assert not (tmp_path / "bad").exists()


def test_a_loss_that_turns_nan_stops_training_and_keeps_the_last_finite_checkpoint(tmp_path, monkeypatch,
                                                                                  real_recording,
                                                                                  synthetic_recording):
    import hmdtrack_models.train as training

    real_loss, calls = training.loss_eq9, []

    def nan_at_third_step(*args, **kwargs):
        calls.append(1)
        total, parts = real_loss(*args, **kwargs)
        return (total * float("nan"), parts) if len(calls) == 3 else (total, parts)

    monkeypatch.setattr(training, "loss_eq9", nan_at_third_step)
    cfg = config(tmp_path, real_recording, synthetic_recording, steps=6, checkpoint_every=2)
    said = r"the loss is nan at step 3 \(H .*\).*Lower --lr .* or bound the gradients \(--clip-grad-norm"
    with pytest.raises(training.DivergedError, match=said):
        train(cfg, progress=False)
    state = torch.load(tmp_path / "t" / "checkpoint.pt")
    assert state["step"] == 2
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())
    assert len(losses(tmp_path / "t")) == 2  # no NaN row in the metrics


def test_session_bound_is_what_a_reader_of_deviations_alone_can_reach(real_recording, synthetic_recording):
    bound = script("session_bound")
    z = bound.ground_truth_z(str(real_recording))
    # Its own mean as the offset: the whole session's deviations give z back exactly; the causal ones do not
    # (the first frame is its own mean).
    own = bound.bounds(z, z.mean(axis=0), warmup=4)
    assert own["whole"] == pytest.approx(1.0) and own["causal"] < 1.0 and "causal_after_4_frames" in own
    # Another recording's mean: every dimension misses by the difference of the means, hand-computed.
    other = bound.ground_truth_z(str(synthetic_recording)).mean(axis=0)
    expected = 1.0 - np.mean((z.mean(axis=0) - other) ** 2 / z.var(axis=0))
    assert bound.bounds(z, other)["whole"] == pytest.approx(expected, rel=1e-9) and expected < 1.0
    np.testing.assert_allclose(bound.running_mean(z)[[0, -1]], [z[0], z.mean(axis=0)], rtol=1e-12)


def test_session_bound_prices_each_facial_parameter_by_the_avatar_map(real_recording):
    from hmdtrack_models.sim.avatar import AvatarCode
    from hmdtrack_models.sim.expression import INDEX

    bound = script("session_bound")
    s = bound.ground_truth(str(real_recording), "expression")
    # The map it prices parameters by is the one the ground truth's z was made with (z.csv holds float32).
    np.testing.assert_allclose(AvatarCode()(s), bound.ground_truth_z(str(real_recording)), atol=1e-5)
    s[:, INDEX["tongue_out"]] = 0.25
    held = s.mean(axis=0)
    r2 = bound.parameter_r2(s, held)
    assert r2["tongue_out"] == 1.0  # held where it already is: nothing lost
    assert set(r2) == set(INDEX) and r2["jaw_open"] < 1.0 and r2["gaze_yaw"] < 1.0


def test_session_bound_with_a_parameter_unread_is_the_bound_of_an_encoder_blind_to_it(real_recording):
    from hmdtrack_models.sim.avatar import AvatarCode
    from hmdtrack_models.sim.expression import INDEX

    bound = script("session_bound")
    s = bound.ground_truth(str(real_recording), "expression")
    s[:, INDEX["tongue_out"]] = 0.25
    z = AvatarCode()(s)
    offset = z.mean(axis=0) + 0.01
    held = s.mean(axis=0)
    # Blind to nothing, or to a parameter that does not move: the bound of a reader of every deviation.
    for unread in ([], ["tongue_out"]):
        assert bound.unread_bounds(s, held, unread, offset, warmup=4) == pytest.approx(
            bound.bounds(z, offset, warmup=4), rel=1e-12)
    # Blind to the jaw: its deviations are lost, and with them what the bound reached.
    blind = bound.unread_bounds(s, held, ["jaw_open"], offset)
    seeing = bound.bounds(z, offset)
    assert blind["whole"] < seeing["whole"] - 0.01 and blind["causal"] < seeing["causal"] - 0.01
    # By hand, the whole-session figure: z with the jaw at the held value, about its own mean, plus the offset.
    s_blind = s.copy()
    s_blind[:, INDEX["jaw_open"]] = held[INDEX["jaw_open"]]
    z_blind = AvatarCode()(s_blind)
    expected = 1.0 - np.mean(((z_blind - z_blind.mean(axis=0) + offset - z) ** 2).mean(axis=0) / z.var(axis=0))
    assert blind["whole"] == pytest.approx(expected, rel=1e-9)


def test_session_bound_with_referenced_parameters_reads_them_outright():
    from hmdtrack_models.sim.avatar import AvatarCode
    from hmdtrack_models.sim.expression import INDEX, NAMES, sample_trajectory

    bound = script("session_bound")
    # A session as long as the evaluation's (600 frames at 15 Hz): the gaze's running mean then costs what
    # referencing it saves (a 0.67-s recording, the bundled one, is mostly its first moments).
    s = sample_trajectory(600, 15.0, np.random.default_rng(0))
    held = s.mean(axis=0) + 0.02
    nothing = bound.referenced_bounds(s, held, [])
    assert nothing["causal_referenced"] == nothing["causal_expression_space"] < 1.0
    # Every parameter referenced: the expression itself, so z itself.
    assert bound.referenced_bounds(s, held, list(NAMES))["causal_referenced"] == pytest.approx(1.0)
    # The gaze referenced: better than reading its deviations, and by hand.
    gaze = bound.referenced_bounds(s, held, ["gaze_yaw", "gaze_pitch"])
    assert gaze["causal_referenced"] > nothing["causal_referenced"]
    read = s - bound.running_mean(s) + held
    read[:, [INDEX["gaze_yaw"], INDEX["gaze_pitch"]]] = s[:, [INDEX["gaze_yaw"], INDEX["gaze_pitch"]]]
    z = AvatarCode()(s)
    assert gaze["causal_referenced"] == pytest.approx(bound.r2(z, AvatarCode()(read)), rel=1e-12)
    # Unread parameters stay at the held mean in both figures.
    blind = bound.referenced_bounds(s, held, ["gaze_yaw"], unread=["jaw_open"])
    assert blind["causal_referenced"] < bound.referenced_bounds(s, held, ["gaze_yaw"])["causal_referenced"]
    # Centred on the running median (--median): by hand, the median of each column's values so far.
    x = np.array([[0.0, 1.0], [4.0, 1.0], [1.0, 7.0], [2.0, 2.0]])
    np.testing.assert_array_equal(bound.running_median(x), [[0, 1], [2, 1], [1, 1], [1.5, 1.5]])
    median = bound.referenced_bounds(s, held, ["gaze_yaw"], centre=bound.running_median)
    read = s - bound.running_median(s) + held
    read[:, INDEX["gaze_yaw"]] = s[:, INDEX["gaze_yaw"]]
    assert median["causal_referenced"] == pytest.approx(bound.r2(z, AvatarCode()(read)), rel=1e-12)
    mean = bound.referenced_bounds(s, held, ["gaze_yaw"])
    assert median["causal_referenced"] != pytest.approx(mean["causal_referenced"])


def test_bad_training_and_export_arguments_are_refused_by_name_and_leave_nothing(tmp_path, real_recording,
                                                                                 synthetic_recording):
    def cli(*args):
        p = subprocess.run([sys.executable, "-m", "hmdtrack", *map(str, args)], capture_output=True, text=True,
                           timeout=120)
        assert "Traceback" not in p.stderr, p.stderr
        return p.returncode, p.stderr

    for kw, message in (({"steps": 0}, "--steps must be at least 1, got 0"),
                        ({"batch": 0}, "--batch must be at least 1, got 0"),
                        ({"baseline": True}, "the --baseline trains on --synthetic recordings alone; drop --real")):
        with pytest.raises(ValueError, match=message):
            train(config(tmp_path, real_recording, synthetic_recording, **kw), progress=False)
    assert not (tmp_path / "t").exists()
    # Each recording's own domain decides; a contradicting option is said, not silently swapped.
    rc, err = cli("train", "--real", synthetic_recording, "--synthetic", real_recording, synthetic_recording,
                  "--out", tmp_path / "swap", "--steps", "1", "--batch", "4", "--input-size", "32", "--base-width",
                  "4", "--decoder-width", "8", "--threads", "1", "--resume")
    assert rc == 0, err
    assert f"{real_recording} was given as --synthetic but its hmdtrack.yaml says domain real" in err
    assert f"{synthetic_recording} was given as --real but its hmdtrack.yaml says domain synthetic" in err
    assert f"no {tmp_path / 'swap' / 'checkpoint.pt'} to resume: training from step 0" in err
    ckpt = tmp_path / "swap" / "checkpoint.pt"
    # What is not a checkpoint, or a package given for one, is named (the command line printed tracebacks).
    assert cli("export", tmp_path / "nope.pt", "--out", tmp_path / "x") == (
        1, f"hmdtrack export: error: {tmp_path / 'nope.pt'}: no such training checkpoint (hmdtrack train writes "
           f"OUT/checkpoint.pt)\n")
    rc, err = cli("export", real_recording / "hmdtrack.yaml", "--out", tmp_path / "x")
    assert rc == 1 and "hmdtrack.yaml: not a training checkpoint (" in err
    rc, err = cli("translate", "--model", "models/default", "--recording", real_recording, "--out", tmp_path / "g.png")
    assert rc == 1 and "models/default: a model package, not a training checkpoint" in err
    rc, err = cli("translate", "--model", tmp_path / "swap", "--recording", real_recording, "--out",
                  tmp_path / "none" / "g.png")  # the output's folder is checked before anything is read
    assert rc == 1 and f"no folder {tmp_path / 'none'}" in err
    assert load_checkpoint(tmp_path / "swap")[2] == 1  # a run's folder stands for its checkpoint
    rc, err = cli("translate", "--model", ckpt, "--recording", real_recording, "--out", tmp_path / "g.png", "--frames",
                  "0")
    assert rc == 1 and "--frames must be at least 1, got 0" in err
    # An export refused half-way (a synthetic calibration recording for --int8) leaves no package behind.
    rc, err = cli("export", ckpt, "--out", tmp_path / "p8", "--int8", "--calibration-recording", synthetic_recording)
    assert rc == 1 and "real" in err, err
    assert not (tmp_path / "p8").exists() and not list(tmp_path.glob(".p8.partial-*"))
    assert cli("export", ckpt, "--out", tmp_path / "p")[0] == 0
    rc, err = cli("export", ckpt, "--out", tmp_path / "p")
    assert rc == 1 and f"{tmp_path / 'p'}: already exists; refusing to overwrite it" in err

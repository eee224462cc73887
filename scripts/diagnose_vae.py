#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Where a trained checkpoint loses z on real frames (models/README.md, "Where training stands").

On a real recording and its synthetic twin (the same seed, identity and expressions rendered in the
other modality — a diagnosis the simulator allows, never training data), in PyTorch:
- r2 of each, through the checkpoint's own A;
- the paired correlation of mu_y: per dimension, between the synthetic frame and the real frame of the
  same instant, averaged over the dimensions (1: the modalities are aligned);
- r2 with each recording's mean code replaced by the training synthetic frames' mean (`--train-synthetic`):
  what a per-session offset in mu_y costs;
- the within-session oracle: a ridge regression mu_y → z fit on the first half of each recording and
  scored on its second half: how much of z is linearly in mu_y at all, aligned or not;
- how much of each recording y holds and D gives back: the posterior's σ and mu_y's spread over the
  frames (means over y's dimensions), how many dimensions vary more than σ, and D's squared error on
  the un-augmented frames over its standardized target's power, per camera (1: no better than each
  pixel's training mean) — a decoder that reconstructs nothing of a modality leaves its codes to the KL;
- with `--train-real`, whether the real frames' codes hold z at all: a ridge map mu_y → z fit on those
  real recordings' codes with their z (the simulator writes it for real recordings too; a diagnosis,
  never training) and scored on the real recording — near 0 says no one map over people reads z from
  the real codes; and the same with every recording's codes and z centered on their own means (the
  real recording's z put back at the training recordings' mean z): how much of z the codes hold once
  each person's offset is gone (models/README.md, session 10: a third, where the first gives ~0);
- with `--train-synthetic`, r2 with each recording's codes centered on the mean of its frames so far
  (`_r2_causal_centered`: what a runtime that knew only the session's past could do) or on the whole
  recording's (`_r2_centered`), the training synthetic frames' mean code put back; and where z's
  error comes from: the 15 facial parameters (expression.csv) predicted from mu_y by a ridge regression
  fit on those training frames, their r2 on each recording, and z's r2 when one parameter at a time is
  the predicted one and the rest are true (through the simulator's avatar map): 1 minus it is about
  what that parameter's error costs;
- with both `--train-real` and `--train-synthetic`, r2 through A with the real training codes' mean
  offset from the synthetic ones taken out (`real_r2_modality_offset`: A (y − (m_real − m_synthetic))).

  hmdtrack simulate --out EVAL_SYN --domain synthetic --seed 3000 --identity 9 --frames 600 --fps 15 --size 128x128
  .venv/bin/python scripts/diagnose_vae.py CHECKPOINT --real EVAL_REAL --synthetic EVAL_SYN [--train-synthetic S ...]
      [--train-real R ...]
"""

import argparse
import json
from dataclasses import replace

import hmdtrack
import numpy as np
import torch
from hmdtrack_models.data import load_recordings, match_groundtruth
from hmdtrack_models.encoder import ROLES
from hmdtrack_models.evaluate import running_mean, scores, z_r2_one_parameter_replaced
from hmdtrack_models.sim.expression import NAMES
from hmdtrack_models.train import _of_frames, _seen, _session_statistics, limited_threads, load_checkpoint

RIDGE = 10.0  # the oracle's penalty: 300 frames against 257 unknowns per z dimension need one
CROSS_RIDGE = 1.0  # the cross-recording map's: thousands of frames need hardly any


def with_constant(y: np.ndarray) -> np.ndarray:
    """[y 1]: the codes with a constant column, for an affine map."""
    return np.hstack([y, np.ones((len(y), 1))])


def centered(x: np.ndarray) -> np.ndarray:
    """x minus its mean over the frames (axis 0)."""
    return x - x.mean(axis=0)


def ridge(y: np.ndarray, z: np.ndarray, penalty: float) -> np.ndarray:
    """W of z ≈ [y 1] W by ridge regression (the constant's weight penalized alike: it is one of 257)."""
    X = with_constant(y)
    return np.linalg.solve(X.T @ X + penalty * np.eye(X.shape[1]), X.T @ z)


def ridge_r2(y_fit: np.ndarray, z_fit: np.ndarray, y: np.ndarray, z: np.ndarray, penalty: float) -> float:
    """r2 on (y, z) of the ridge map fit on (y_fit, z_fit)."""
    return round(scores(z, with_constant(y) @ ridge(y_fit, z_fit, penalty))["r2"], 4)


def centered_ridge_r2(y_each: list[np.ndarray], z_each: list[np.ndarray], y: np.ndarray, z: np.ndarray,
                      penalty: float) -> float:
    """r2 on (y, z) of the ridge map fit on recordings' codes and z each centered on its own recording's
    mean; (y, z)'s codes centered on theirs and its z predicted about the fitting recordings' mean z
    (the recording's own mean z is what a runtime does not know)."""
    W = ridge(np.concatenate([centered(c) for c in y_each]), np.concatenate([centered(t) for t in z_each]), penalty)
    return round(scores(z, np.concatenate(z_each).mean(axis=0) + with_constant(centered(y)) @ W)["r2"], 4)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--real", required=True)
    ap.add_argument("--synthetic", required=True, help="the real recording's synthetic twin")
    ap.add_argument("--train-synthetic", nargs="*", default=[],
                    help="training synthetic recordings (for the mean code and the facial parameters' regression)")
    ap.add_argument("--train-real", nargs="*", default=[],
                    help="training real recordings with their z (for the cross-recording ridge map on real codes)")
    ap.add_argument("--threads", type=int, default=2, help="torch's threads and its BLAS library's (as train's)")
    args = ap.parse_args()
    with limited_threads(args.threads):
        diagnose(args)


def diagnose(args: argparse.Namespace) -> None:
    model, config, step = load_checkpoint(args.checkpoint)

    def encode(path: str, real: bool):
        frames = load_recordings([path], config.inputs())
        with torch.no_grad():  # as the runtime encodes a session (with session normalization: causally)
            mu, _ = model.encoder.encode_session({r: torch.from_numpy(frames.inputs[r]) for r in ROLES},
                                                 R=torch.full((len(frames),), float(real)),
                                                 neutral=torch.from_numpy(frames.neutral))
        return frames, mu.double().numpy()

    def expression(path: str, frames) -> np.ndarray:
        """The facial parameters s_t of each frame (NaN where none is within 4 ms)."""
        _, truth_t, truth = hmdtrack.RecordingReader(path).read_groundtruth("expression")
        idx = match_groundtruth(frames.timestamps, truth_t, 4_000_000)
        return np.where((idx >= 0)[:, None], truth[np.maximum(idx, 0)], np.nan)

    def r2(z: np.ndarray, y: np.ndarray) -> float:
        with torch.no_grad():
            zp = model.regress(torch.from_numpy(y).float()).double().numpy()
        return round(scores(z, zp)["r2"], 4)

    out = {"checkpoint": args.checkpoint, "step": step}
    codes = {}
    train_mean = W_s = None
    if args.train_synthetic:
        encoded = [(p, *encode(p, False)) for p in args.train_synthetic]
        y_train = np.concatenate([y for _, _, y in encoded])
        s_train = np.concatenate([expression(p, f) for p, f, _ in encoded])
        train_mean = y_train.mean(axis=0)
        ok = np.isfinite(s_train).all(axis=1)
        W_s = ridge(y_train[ok], s_train[ok], CROSS_RIDGE)
    for name, path, real in (("real", args.real, True), ("synthetic", args.synthetic, False)):
        frames, y = encode(path, real)
        ok = np.isfinite(frames.z).all(axis=1)
        z, y, t = frames.z[ok].astype(np.float64), y[ok], frames.timestamps[ok]
        codes[name] = (t, y)
        out[f"{name}_r2"] = r2(z, y)
        out[f"{name}_code"] = code_and_reconstruction(model, config, frames, real)
        if train_mean is not None:
            out[f"{name}_r2_centered"] = r2(z, centered(y) + train_mean)
            out[f"{name}_r2_causal_centered"] = r2(z, y - running_mean(y) + train_mean)
            s_true = expression(path, frames)[ok]
            s_pred = with_constant(y) @ W_s
            out[f"{name}_parameter_r2"], out[f"{name}_z_r2_one_parameter_predicted"] = parameter_scores(s_true, s_pred)
        half = len(y) // 2
        out[f"{name}_oracle_r2"] = ridge_r2(y[:half], z[:half], y[half:], z[half:], RIDGE)
        if real and args.train_real:
            fit = [encode(p, True) for p in args.train_real]
            y_each = [c[np.isfinite(f.z).all(axis=1)] for f, c in fit]
            z_each = [f.z[np.isfinite(f.z).all(axis=1)].astype(np.float64) for f, _ in fit]
            if not sum(map(len, z_each)):
                raise SystemExit(f"--train-real {' '.join(args.train_real)}: no frame with ground-truth z")
            out["real_cross_recording_ridge_r2"] = ridge_r2(np.concatenate(y_each), np.concatenate(z_each), y, z,
                                                            CROSS_RIDGE)
            out["real_cross_recording_ridge_r2_centered"] = centered_ridge_r2(y_each, z_each, y, z, CROSS_RIDGE)
            if train_mean is not None:  # the real training codes' mean, every frame of them (no z needed)
                real_mean = np.concatenate([c for _, c in fit]).mean(axis=0)
                out["real_r2_modality_offset"] = r2(z, y - (real_mean - train_mean))
    # Pair each synthetic frame with the real frame nearest in time (within 4 ms).
    (ts, ys), (tr, yr) = codes["synthetic"], codes["real"]
    j = match_groundtruth(ts, tr, 4_000_000)
    keep = j >= 0
    a, b = ys[keep], yr[j[keep]]
    live = (a.std(axis=0) > 1e-6) & (b.std(axis=0) > 1e-6)
    corr = [np.corrcoef(a[:, d], b[:, d])[0, 1] for d in np.nonzero(live)[0]]
    out["paired_frames"] = int(keep.sum())
    out["paired_correlation"] = round(float(np.mean(corr)), 3) if corr else None
    print(json.dumps(out))


def code_and_reconstruction(model, config, frames, real: bool) -> dict:
    """The posterior's σ and mu_y's spread over the frames (means over y's dimensions), the dimensions
    whose spread exceeds their mean σ, and per camera D's mean squared error on its standardized target
    over that target's mean square, on the frames as training prepares them without augmentation."""
    H = {r: torch.from_numpy(frames.inputs[r]) for r in ROLES}
    R = torch.full((len(frames),), float(real))
    session = _session_statistics(model.encoder, frames) if config.session_normalization else None
    with torch.no_grad():
        inputs, targets = _seen(model.encoder, H, torch.Generator().manual_seed(0), replace(config, augment=False),
                                _of_frames(session, frames.recording))
        out = model(inputs, R, sample=False, highpassed=True, targets=targets)
    sigma, spread = torch.exp(out["log_sigma"]).mean(0), out["mu"].std(0)
    error = {r: round(float(((out["H_hat"][r] - out["H"][r]) ** 2).mean() / (out["H"][r] ** 2).mean()), 3)
             for r in ROLES}
    return {"sigma": round(float(sigma.mean()), 3), "spread": round(float(spread.mean()), 3),
            "dims_above_sigma": int((spread > sigma).sum()), "decoder_error_over_power": error}


def parameter_scores(s_true: np.ndarray, s_pred: np.ndarray) -> tuple[dict, dict]:
    """Per facial parameter: r2 of its prediction (None where it does not vary in the recording), and z's
    r2 (the avatar map's) with that parameter predicted and the others true."""
    var = s_true.var(axis=0)
    param = {}
    for j, name in enumerate(NAMES):
        err = ((s_pred[:, j] - s_true[:, j]) ** 2).mean()
        param[name] = round(float(1 - err / var[j]), 3) if var[j] > 1e-9 else None
    z_one = {name: round(v, 3) for name, v in z_r2_one_parameter_replaced(s_true, s_pred).items()}
    return param, z_one


if __name__ == "__main__":
    main()

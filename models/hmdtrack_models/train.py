# SPDX-License-Identifier: Apache-2.0
"""Training the tracking VAE (§5.1, eq. 9) and the synthetic-only baseline the paper argues against.

Runs on one process, or under torchrun with DistributedDataParallel (gloo on CPU, NCCL on CUDA):
every rank samples its own batches, rank 0 writes the metrics and checkpoints. With Debian 12's
torch 1.13 on Python 3.11, torchrun's default --redirects/--tee value "0" does not parse (Python 3.11
no longer lists the zero member of an IntFlag); pass `--redirects 1 --tee 1`.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import threadpoolctl
import torch

from .data import ROLES, FrameSet, load_recordings
from .encoder import LOG_FLOOR, HeadsetEncoder, pixel_statistics, session_cameras, session_statistics
from .vae import (
    AUGMENT_GAIN,
    AUGMENT_ROTATION_DEG,
    AUGMENT_SCALE,
    AUGMENT_SHIFT,
    LAMBDA_A,
    LAMBDA_H,
    LAMBDA_Y,
    HeadsetDecoder,
    TrackingVAE,
    augment,
    gaussian_blur,
    illumination,
    input_noise,
    loss_eq9,
    sensor_noise,
)

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.csv"
NORMALIZATION = {"mean": 0.5, "std": 0.5}


@dataclass
class TrainConfig:
    real: list[str] = field(default_factory=list)
    synthetic: list[str] = field(default_factory=list)
    out: str = "train"
    steps: int = 1000
    batch: int = 16
    real_batch: int = 0  # the tracking VAE's real frames per batch, the rest synthetic (0: half, batch // 2)
    lr: float = 2e-4
    lr_schedule: str = "constant"  # or "cosine": lr · ½(1 + cos(π · step / steps)), see learning_rate()
    clip_grad_norm: float = 0.0  # each step's gradients scaled to this total L2 norm where above it (0: never)
    seed: int = 0
    input_size: int = 64
    eye_input_size: int = 0  # the eye cameras' input side (0: input_size); models/README.md, session 14
    base_width: int = 16
    kernel_size: int = 3
    decoder_width: int = 64
    decoder_start: int = 1  # the side of the decoder FC's map (the paper's 1: 1×1), vae.DecoderBranch
    decoder_pool: int = 1  # D reconstructs its target averaged over blocks of this side (TrackingVAE's target_pool)
    z_dim: int = 256
    device: str = "cpu"
    checkpoint_every: int = 200
    baseline: bool = False  # synthetic frames only, no decoder: z ≈ A mu_y (the paper's straw man)
    # Diagnosis only: the baseline learns z from the real recordings' own ground truth instead, which §5.1's
    # setting never has — what an encoder reads of real frames when the transfer costs nothing
    # (models/README.md, session 15).
    labelled_real: bool = False
    augment: bool = True
    threads: int = 0
    lambda_a: float = LAMBDA_A  # eq. 9's λ_A (λ_H = 1 as the paper's)
    lambda_y: float = LAMBDA_Y  # eq. 9's λ_Y, the KL's weight
    highpass_sigma: float = 0.0  # HeadsetEncoder.log_highpass's blur in input pixels (0: none)
    contrast_sigma: float = 0.0  # HeadsetEncoder.local_contrast's blur in input pixels (0: none)
    decoder_target: str = "input"  # what D reconstructs: the encoder's input, or "highpass": the log high-pass
    decoder_blur: float = 0.0  # D reconstructs its target blurred by a Gaussian of this many pixels (0: none)
    augment_gain: float = AUGMENT_GAIN  # augmentation: intensity (log-contrast, high-passed) gain in 1 ± this
    augment_blur: float = 0.0  # augmentation: a Gaussian blur of σ ~ U(0, this) input pixels per image
    augment_noise: float = 0.0  # augmentation: the sensor's noise times k ~ U(0, this) per image (vae.sensor_noise)
    augment_light: float = 0.0  # augmentation: intensities times exp(a random smooth field), vae.illumination
    log_floor: float = LOG_FLOOR  # HeadsetEncoder.log_highpass: log(I + this)
    augment_shift: float = AUGMENT_SHIFT  # augmentation: translation in ± this fraction of the image's side
    augment_scale: float = AUGMENT_SCALE  # augmentation: scale in 1 ± this
    augment_rotation: float = AUGMENT_ROTATION_DEG  # augmentation: rotation in ± this many degrees
    session_normalization: bool = False  # HeadsetEncoder's: each recording standardized with its own statistics
    # HeadsetEncoder's: these cameras centred on each session's neutral hold instead of its mean (models/README.md,
    # session 22)
    session_reference: list[str] = field(default_factory=list)
    # HeadsetEncoder's, an experiment: these cameras centred on each session's per-pixel median (models/README.md,
    # session 27); `hmdtrack export` refuses it, the runtime keeps no running median
    session_median: list[str] = field(default_factory=list)
    augment_input_noise: float = 0.0  # augmentation: white noise, std ~ U(min, this), on each standardized input
    augment_input_noise_min: float = 0.0  # the least standard deviation of that noise

    def input_sizes(self) -> dict[str, tuple[int, int]]:
        """(height, width) of each role's encoder input: square, the eyes' `eye_input_size` where set."""
        eye = self.eye_input_size or self.input_size
        return {r: (eye, eye) if r.startswith("eye") else (self.input_size, self.input_size) for r in ROLES}

    def inputs(self) -> list[dict]:
        return [{"role": r, "name": r, "width": w, "height": h, **NORMALIZATION}
                for r, (h, w) in self.input_sizes().items()]


def build_model(config: TrainConfig) -> TrackingVAE:
    sizes = config.input_sizes()
    encoder = HeadsetEncoder(sizes, base_width=config.base_width, kernel_size=config.kernel_size,
                             highpass_sigma=config.highpass_sigma, contrast_sigma=config.contrast_sigma,
                             input_normalization=(NORMALIZATION["mean"], NORMALIZATION["std"]),
                             log_floor=config.log_floor, session_normalization=config.session_normalization,
                             session_reference=tuple(config.session_reference),
                             session_median=tuple(config.session_median))
    pool = config.decoder_pool
    decoder = HeadsetDecoder({r: (h // max(1, pool), w // max(1, pool)) for r, (h, w) in sizes.items()},
                             base_width=config.decoder_width, kernel_size=4, start_side=config.decoder_start)
    # D's targets are not the encoder's inputs where they are another image, blurred, or without the noise.
    separate = config.decoder_target != "input" or config.decoder_blur > 0 or config.augment_input_noise > 0
    return TrackingVAE(encoder, decoder, config.z_dim, separate_targets=separate, target_pool=pool)


def _distributed(device: str) -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device == "cuda" else "gloo")
    return (torch.distributed.get_rank(), world) if world > 1 else (0, 1)


def train(config: TrainConfig, resume: bool = False, progress: bool = True) -> Path:
    """Trains and returns the path of the final checkpoint."""
    # A bad configuration is refused before anything is written or any process group joined.
    if config.labelled_real and not (config.baseline and config.real and not config.synthetic):
        raise ValueError("train: --labelled-real trains the --baseline on --real recordings alone (their z as the "
                         "labels; no --synthetic)")
    if not config.synthetic and not config.labelled_real:
        raise ValueError("train: give at least one --synthetic recording (z is learned from them)")
    if not config.real and not config.baseline:
        raise ValueError("train: the tracking VAE needs --real recordings too (or train the --baseline)")
    if config.baseline and config.real and not config.labelled_real:
        raise ValueError("train: the --baseline trains on --synthetic recordings alone; drop --real (its frames "
                         "would not be used)")
    for name, value, least in (("steps", config.steps, 1), ("batch", config.batch, 1),
                               ("checkpoint-every", config.checkpoint_every, 1)):
        if value < least:
            raise ValueError(f"train: --{name} must be at least {least}, got {value}")
    if not config.baseline and config.real_batch and not 0 < config.real_batch < config.batch:
        raise ValueError(f"train: --real-batch must be from 1 to {config.batch - 1} (a batch of {config.batch} with "
                         f"synthetic frames in it), got {config.real_batch}")
    ranges = (("augment-shift", config.augment_shift, 0.5), ("augment-scale", config.augment_scale, 1.0),
              ("augment-gain", config.augment_gain, 1.0), ("augment-rotation", config.augment_rotation, 180.0),
              ("augment-blur", config.augment_blur, math.inf), ("contrast-sigma", config.contrast_sigma, math.inf),
              ("highpass-sigma", config.highpass_sigma, math.inf), ("lambda-y", config.lambda_y, math.inf),
              ("augment-noise", config.augment_noise, math.inf), ("augment-light", config.augment_light, math.inf),
              ("decoder-blur", config.decoder_blur, math.inf), ("clip-grad-norm", config.clip_grad_norm, math.inf),
              ("augment-input-noise", config.augment_input_noise, math.inf))
    for name, value, top in ranges:
        if not 0 <= value < top:
            raise ValueError(f"train: --{name} must be at least 0 and below {top:g}, got {value:g}")
    if config.input_size < 1 or config.eye_input_size < 0:
        raise ValueError(f"train: --input-size must be positive and --eye-input-size positive or 0 (the same), got "
                         f"{config.input_size} and {config.eye_input_size}")
    sides = sorted({side for size in config.input_sizes().values() for side in size})
    blur_radius = math.ceil(3 * config.decoder_blur)
    if config.decoder_blur > 0 and blur_radius >= sides[0]:
        raise ValueError(f"train: --decoder-blur {config.decoder_blur:g}: the blur's radius {blur_radius} is not "
                         f"smaller than the {sides[0]}-pixel input")
    if config.decoder_pool < 1 or any(side % config.decoder_pool for side in sides):
        inputs = f"{' and '.join(map(str, sides))}-pixel input{'s' if len(sides) > 1 else ''}"
        raise ValueError(f"train: --decoder-pool must be a positive divisor of the {inputs}, got {config.decoder_pool}")
    if not 1 <= config.decoder_start <= sides[0] // config.decoder_pool:
        raise ValueError(f"train: --decoder-start must be from 1 to the decoder's "
                         f"{sides[0] // config.decoder_pool}-pixel output, got {config.decoder_start}")
    if not config.log_floor > 0:
        raise ValueError(f"train: --log-floor must be positive, got {config.log_floor:g}")
    if config.decoder_target not in DECODER_TARGETS:
        raise ValueError(f"train: --decoder-target must be one of {', '.join(DECODER_TARGETS)}, "
                         f"got {config.decoder_target!r}")
    if config.decoder_target == "highpass" and config.contrast_sigma <= 0:
        raise ValueError("train: --decoder-target highpass needs --contrast-sigma (without it the input is the "
                         "log high-pass already)")
    photometric = config.augment and (config.augment_light > 0 or config.augment_noise > 0)
    if config.decoder_target == "clean" and not photometric:
        raise ValueError("train: --decoder-target clean needs --augment-light or --augment-noise (without them the "
                         "input is the clean image)")
    if config.augment_input_noise > 0 and not config.session_normalization:
        raise ValueError("train: --augment-input-noise needs --session-normalization (the noise is in the units of "
                         "the session-standardized input)")
    for option, cameras in (("--session-reference", config.session_reference),
                            ("--session-median", config.session_median)):
        session_cameras(f"train: {option}", cameras, config.session_normalization, "--session-normalization")
    if set(config.session_median) & set(config.session_reference):
        raise ValueError("train: a camera is centred on its session's neutral hold (--session-reference) or on its "
                         "median (--session-median), not both")
    if not 0 <= config.augment_input_noise_min <= config.augment_input_noise:
        raise ValueError(f"train: --augment-input-noise-min must be from 0 to --augment-input-noise "
                         f"({config.augment_input_noise:g}), got {config.augment_input_noise_min:g}")
    if config.lr_schedule not in LR_SCHEDULES:
        raise ValueError(f"train: --lr-schedule must be one of {', '.join(LR_SCHEDULES)}, got {config.lr_schedule!r}")
    rank, world = _distributed(config.device)
    out = Path(config.out)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    with limited_threads(config.threads or max(1, (os.cpu_count() or 1) // world)):
        return _train(config, resume, progress, rank, world, out)


@contextlib.contextmanager
def limited_threads(n: int):
    """torch's own thread pool and the BLAS libraries' pools at n threads each while inside.

    Debian's torch starts with one thread of its own (docs/performance.md) and leaves its matrix
    products to OpenBLAS (pthreads), whose pool torch.set_num_threads does not reach: it keeps one
    thread per core, and its idle workers wait by spinning in sched_yield. Two trainings side by side
    on two cores with `--threads 1` each then kept four threads busy: the default's VAE took 1.66 s a
    step beside the baseline, 0.17 s with both pools at one thread (docs/performance.md, session 20).
    """
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        with threadpoolctl.threadpool_limits(n, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(before)


def blas_threads() -> list[int]:
    """The thread count of each BLAS library's pool loaded in this process (what limited_threads sets)."""
    return [pool["num_threads"] for pool in threadpoolctl.threadpool_info() if pool["user_api"] == "blas"]


def _train(config: TrainConfig, resume: bool, progress: bool, rank: int, world: int, out: Path) -> Path:
    device = torch.device(config.device)

    if config.labelled_real:  # the real frames take the synthetic ones' place: labelled, and the only modality
        data = load_recordings(config.real, config.inputs(), config.z_dim)
        data.real = np.zeros(len(data), bool)
    else:
        data = load_recordings([*config.synthetic, *([] if config.baseline else config.real)], config.inputs(),
                               config.z_dim)
    if rank == 0 and not config.labelled_real:
        # Each recording's own domain decides what it is in training; say where it contradicts the option. The
        # recordings were loaded in the options' order, --synthetic's then --real's.
        flags = ["--synthetic"] * len(config.synthetic) + ["--real"] * (len(data.recordings) - len(config.synthetic))
        for k, (path, flag) in enumerate(zip(data.recordings, flags)):
            real = data.real[data.recording == k]
            if len(real) and bool(real[0]) != (flag == "--real"):
                print(f"hmdtrack train: warning: {path} was given as {flag} but its hmdtrack.yaml says domain "
                      f"{'real' if real[0] else 'synthetic'}; it trains as that", file=sys.stderr)
    syn_idx = np.nonzero(~data.real & np.isfinite(data.z).all(axis=1))[0]
    real_idx = np.nonzero(data.real)[0]
    if len(syn_idx) == 0:
        which = "real" if config.labelled_real else "synthetic"
        raise ValueError(f"train: the {which} recordings have no frames with ground-truth z (groundtruth/z.csv)")

    torch.manual_seed(config.seed)
    model = build_model(config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    step = 0
    ckpt_path = out / CHECKPOINT
    if resume and not ckpt_path.exists() and rank == 0 and progress:
        print(f"hmdtrack train: no {ckpt_path} to resume: training from step 0", file=sys.stderr)
    if resume and ckpt_path.exists():  # the measured statistics come back with the checkpoint's buffers
        state = torch.load(ckpt_path, map_location=device)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        step = state["step"]
    # Derived from the data, not saved: a resumed run measures them anew, the same.
    session = _session_statistics(model.encoder, data) if config.session_normalization else None
    if step == 0:
        _measure_statistics(model, data, syn_idx, real_idx, config, session)
    trained = model
    if world > 1:
        # The baseline leaves the decoder out of its loss: DDP must not wait for its gradients.
        trained = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=config.baseline)
    # One generator per rank and step: a resumed run draws what the uninterrupted one would have.
    metrics_file = None
    if rank == 0:
        new = not (out / METRICS).exists() or not resume
        metrics_file = open(out / METRICS, "w" if new else "a", newline="")  # noqa: SIM115
        writer = csv.writer(metrics_file)
        if new:
            writer.writerow(["step", "loss", "H", "A", "KL", "seconds"])
        (out / "config.json").write_text(json.dumps(asdict(config), indent=2) + "\n")
    bar = None
    if rank == 0 and progress:
        from tqdm import tqdm

        bar = tqdm(total=config.steps, initial=step, desc="train", unit="step", file=sys.stderr)
    started = time.perf_counter()
    try:
        while step < config.steps:
            g = torch.Generator().manual_seed(config.seed * 1_000_003 + step * world + rank)
            for group in optimizer.param_groups:
                group["lr"] = learning_rate(config, step)
            batch = _batch(data, syn_idx, real_idx, config, g)
            H = {r: torch.from_numpy(batch["inputs"][r]).to(device) for r in ROLES}
            H, targets = _seen(model.encoder, H, g, config, _of_frames(session, batch["recording"], device))
            z = torch.from_numpy(batch["z"]).to(device)
            R = torch.from_numpy(batch["real"].astype(np.float32)).to(device)
            optimizer.zero_grad()
            if config.baseline:
                # Through the (DDP-wrapped) model, so that gradients are averaged across ranks too.
                result = trained(H, R, sample=False, decode=False, highpassed=True)
                loss = (((z - result["z_hat"]) / result["z_scale"]) ** 2).sum() / z.shape[0]
                parts = {"H": torch.tensor(0.0), "A": loss.detach(), "KL": torch.tensor(0.0)}
            else:
                result = trained(H, R, generator=g, highpassed=True, targets=targets)
                # D reconstructs the images as the encoder sees them: standardized per pixel.
                loss, parts = loss_eq9(result["H"], result, z, synthetic=1 - R,
                                       lambdas=(LAMBDA_H, config.lambda_a, config.lambda_y))
            if not torch.isfinite(loss):
                # Before the step, so that the weights and the checkpoint on disk stay the last finite ones.
                terms = ", ".join(f"{k} {parts[k].item():.4g}" for k in ("H", "A", "KL"))
                raise DivergedError(f"train: the loss is {loss.item()} at step {step + 1} ({terms}); "
                                    f"{ckpt_path} holds the last checkpoint before it. Lower --lr "
                                    f"({learning_rate(config, step):g} at this step) or bound the gradients "
                                    f"(--clip-grad-norm; models/README.md, session 21).")
            loss.backward()
            if config.clip_grad_norm:  # after backward: under DDP the gradients are every rank's average by then
                torch.nn.utils.clip_grad_norm_(model.parameters(), config.clip_grad_norm)
            optimizer.step()
            step += 1
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{loss.item():.4f}")
            if rank == 0:
                writer.writerow([step, f"{loss.item():.6g}", *(f"{parts[k].item():.6g}" for k in ("H", "A", "KL")),
                                 f"{time.perf_counter() - started:.3f}"])
                metrics_file.flush()  # so that a running training can be watched
                if step % config.checkpoint_every == 0 or step == config.steps:
                    _save(ckpt_path, model, optimizer, step, config)
    finally:
        if bar is not None:
            bar.close()
        if metrics_file is not None:
            metrics_file.close()
    if world > 1:
        torch.distributed.barrier()
    return ckpt_path


class DivergedError(RuntimeError):
    """The loss became infinite or NaN: training stopped before the step that would have spread it."""


LR_SCHEDULES = ("constant", "cosine")
DECODER_TARGETS = ("input", "highpass", "clean", "intensity")


def learning_rate(config: TrainConfig, step: int) -> float:
    """The learning rate of step `step` (0-based): `lr` throughout, or decayed along half a cosine to 0 at
    the last step (Loshchilov & Hutter 2017, SGDR, without restarts). A function of the step alone, so a
    resumed run continues the schedule where it stopped."""
    if config.lr_schedule == "cosine":
        return config.lr * 0.5 * (1.0 + math.cos(math.pi * step / max(1, config.steps)))
    return config.lr


def _measure_statistics(model: TrackingVAE, data: FrameSet, syn_idx, real_idx, config: TrainConfig,
                        session: dict | None = None) -> None:
    """The buffers a run starts with, measured on its training frames."""
    # A regresses standardized z (TrackingVAE): z's per-dimension means spread far more than z varies
    # within a dimension, and its spread differs by dimension.
    with torch.no_grad():
        z_syn = data.z[syn_idx].astype(np.float64)
        model.z_mean.copy_(torch.from_numpy(z_syn.mean(axis=0)))
        model.z_scale.copy_(torch.from_numpy(np.maximum(z_syn.std(axis=0), 1e-6)))
    # Each modality's per-pixel statistics (HeadsetEncoder.standardize), measured on its training
    # frames as augmentation moves them (the encoder sees them moved in training, and the headset's
    # slip moves them at run time: a pixel that is background in every frame as recorded is not in
    # every frame as seen). The baseline never sees a real frame: it standardizes real ones as synthetic.
    # With session normalization the encoder's inputs are standardized already (each recording with its
    # own statistics): its per-modality statistics stay the identity. So do D's targets' where they are
    # the input before `augment_input_noise` (which needs session normalization): the encoder's units.
    # Other targets are measured.
    separate = hasattr(model, f"target_mean_{ROLES[0]}")
    measure_targets = separate and not (config.decoder_target == "input" and config.decoder_blur == 0)
    if session is not None and not measure_targets:
        return
    g_stats = torch.Generator().manual_seed(config.seed)

    def statistics(role, idx):
        """Per-pixel statistics of the encoder's inputs and of D's targets (None: D's targets are the inputs)."""
        inputs, targets = [], []
        with torch.no_grad():
            for i in range(0, len(idx), 1024):
                part = idx[i:i + 1024]
                frames = None if session is None else {role: _of_frames(session, data.recording[part])[role]}
                seen, target = _seen(model.encoder, {role: torch.from_numpy(data.inputs[role][part])}, g_stats, config,
                                     frames)
                inputs.append(seen[role].numpy())
                targets.append(None if target is None else target[role].numpy())
        return pixel_statistics(np.concatenate(inputs)), (None if targets[0] is None else
                                                          pixel_statistics(np.concatenate(targets)))

    for role in ROLES:
        synthetic = statistics(role, syn_idx)
        real = statistics(role, real_idx) if len(real_idx) else synthetic
        for modality, (inputs, targets) in (("synthetic", synthetic), ("real", real)):
            if session is None:
                model.encoder.set_pixel_statistics(role, modality, *inputs)
            if measure_targets:
                model.set_target_statistics(role, modality, *targets)


def _session_statistics(encoder: HeadsetEncoder, data: FrameSet) -> dict:
    """Each training recording's session statistics (encoder.session_statistics of its transformed frames, as
    recorded: a recording is a session, and the headset's slip is what augmentation adds within it), the
    cameras of the encoder's session reference centred on the mean of the recording's neutral hold instead:
    role -> (centres [K, 1, H, W], spreads [K, 1, 1, 1]) for the K recordings."""
    out = {}
    for role in ROLES:
        means, spreads = [], []
        for k in range(len(data.recordings)):
            idx = np.nonzero(data.recording == k)[0]
            if len(idx) == 0:  # no complete headset frame: nothing of it is ever drawn
                means.append(torch.zeros(1, 1, *data.inputs[role].shape[2:]))
                spreads.append(torch.ones(1, 1, 1, 1))
                continue
            with torch.no_grad():
                h = torch.cat([encoder.input_transform(torch.from_numpy(data.inputs[role][idx[i:i + 1024]]), role)
                               for i in range(0, len(idx), 1024)])
                mean, spread = session_statistics(h, encoder.session_floor)
                if role in encoder.session_median:
                    mean = h.median(dim=0, keepdim=True).values
                if role in encoder.session_reference:
                    held = torch.from_numpy(data.neutral[idx])
                    if not held.any():
                        raise ValueError(f"train: {data.recordings[k]}: no frame of a neutral hold (metadata "
                                         f"neutral_hold_end_ns), which the session reference of {role} needs "
                                         f"(hmdtrack simulate --neutral-hold; docs/recording-format.md)")
                    mean = h[held].mean(dim=0, keepdim=True)
            means.append(mean)
            spreads.append(spread)
        out[role] = (torch.cat(means), torch.cat(spreads))
    return out


def _of_frames(session: dict | None, recording: np.ndarray, device: torch.device | None = None) -> dict | None:
    """The session statistics of each frame of a batch (by its recording), role -> (mean, spread)."""
    if session is None:
        return None
    k = torch.from_numpy(np.asarray(recording, dtype=np.int64))
    return {r: (m[k].to(device), s[k].to(device)) for r, (m, s) in session.items()}


def _seen(encoder: HeadsetEncoder, H: dict, g: torch.Generator, config: TrainConfig,
          session: dict | None = None) -> tuple[dict, dict | None]:
    """Images as the encoder's standardization takes them in training: through the encoder's input
    transform (log high-pass, local contrast, where it has them; with `session`, each frame's session
    statistics role -> (mean, spread), then standardized with them), then augmented — after it, so that
    the moved image's border is no edge and the gain acts on the log-contrast, which a gain on the
    intensity would not change. Returns (inputs, D's targets): with `decoder_target` "highpass" the
    targets are the log high-passed images before the local contrast normalization, moved with them
    (two channels of one augmentation); with "clean" the targets are the inputs as they would be without
    the photometric augmentation (illumination, sensor noise; standardized with the session's statistics
    where the inputs are), moved with them: the encoder sees the
    frame lit anew and D asks it for the face, not for the light; with "intensity" the targets are the
    frames' intensities as loaded (p / std: black outside the moved image, the gain an intensity gain),
    before the input transform and the photometric augmentation, moved with the inputs — the log
    amplifies a dark real frame's noise and the high-pass takes out the large changes (a jaw opening)
    its intensities show. Neither target moved r2; D reconstructed no more of the real frames
    (models/README.md, session 8). Otherwise None, D reconstructs the inputs. With `decoder_blur`
    the targets are blurred: the sensor's noise is white, and the blur takes most of it out of what D
    is asked to reconstruct (measured in models/README.md, session 7: r2 did not change). With
    `augment_input_noise` white noise is added to the inputs last (`input_noise`), and D's targets are
    the inputs before it. A session's statistics come from its frames as recorded: the photometric
    augmentation lights each frame anew after them, where at run time a session's own light is in its
    statistics and taken out (what is left of it is what the augmentation is for)."""
    two = config.decoder_target != "input"

    def standardized(r, h):  # with the session's statistics, where it has them
        return h if session is None else (h - session[r][0]) / session[r][1]

    X = {}
    for r, x in H.items():
        clean = x
        if config.augment and config.augment_light > 0:  # on the intensities, before the sensor's noise and the log
            x = illumination(x, config.augment_light, g, mean=NORMALIZATION["mean"], std=NORMALIZATION["std"])
        if config.augment and config.augment_noise > 0:  # on the intensities, before the log
            x = sensor_noise(x, config.augment_noise, g, mean=NORMALIZATION["mean"], std=NORMALIZATION["std"])
        hp = encoder.log_highpass(x, r)
        seen = standardized(r, encoder.local_contrast(hp, r))
        if config.decoder_target == "highpass":
            seen = torch.cat([seen, hp], dim=1)
        elif config.decoder_target == "clean":
            # The input's own standardization, without the photometric augmentation.
            seen = torch.cat([seen, standardized(r, encoder.input_transform(clean, r))], dim=1)
        elif config.decoder_target == "intensity":
            intensity = (clean * NORMALIZATION["std"] + NORMALIZATION["mean"]) / NORMALIZATION["std"]
            seen = torch.cat([seen, intensity], dim=1)
        X[r] = seen
    if config.augment:
        # A high-passed or session-standardized image is 0 where nothing is, and its gain is on itself.
        zero_mean = encoder.highpass_sigma > 0 or session is not None
        X = {r: augment(x, g, highpassed=zero_mean, max_gain=config.augment_gain, max_blur=config.augment_blur,
                        max_shift=config.augment_shift, max_scale=config.augment_scale,
                        max_rotation_deg=config.augment_rotation)
             for r, x in X.items()}
    inputs, targets = ({r: x[:, :1] for r, x in X.items()}, {r: x[:, 1:] for r, x in X.items()}) if two else (X, None)
    if config.decoder_blur > 0:
        targets = {r: gaussian_blur(x, config.decoder_blur) for r, x in (targets or inputs).items()}
    if config.augment and config.augment_input_noise > 0:
        targets = inputs if targets is None else targets
        inputs = {r: input_noise(x, config.augment_input_noise, g, config.augment_input_noise_min)
                  for r, x in inputs.items()}
    return inputs, targets


def _batch(data: FrameSet, syn_idx, real_idx, config: TrainConfig, g: torch.Generator) -> dict:
    """`real_batch` real frames (half the batch unless set), the rest synthetic (all synthetic for the baseline),
    drawn with replacement."""
    n_real = 0 if config.baseline or len(real_idx) == 0 else (config.real_batch or config.batch // 2)
    pick_s = syn_idx[torch.randint(len(syn_idx), (config.batch - n_real,), generator=g).numpy()]
    pick_r = real_idx[torch.randint(len(real_idx), (n_real,), generator=g).numpy()] if n_real else pick_s[:0]
    idx = np.concatenate([pick_s, pick_r])
    return {"inputs": {r: data.inputs[r][idx] for r in ROLES}, "z": data.z[idx], "real": data.real[idx],
            "recording": data.recording[idx]}


def _save(path: Path, model, optimizer, step, config):
    tmp = path.with_suffix(".tmp")
    torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(), "step": step,
                "config": asdict(config)}, tmp)
    os.replace(tmp, path)  # a crash mid-write leaves the previous checkpoint


def load_checkpoint(path: str | Path) -> tuple[TrackingVAE, TrainConfig, int]:
    """The model, its training configuration and step of a checkpoint `hmdtrack train` wrote (a run's folder
    stands for its checkpoint.pt)."""
    path = Path(path)
    if path.is_dir():
        if (path / "manifest.json").is_file():
            raise FileNotFoundError(f"{path}: a model package, not a training checkpoint (a package keeps the "
                                    f"encoder and A only; give the training run's checkpoint.pt)")
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such training checkpoint (hmdtrack train writes OUT/checkpoint.pt)")
    try:
        state = torch.load(path, map_location="cpu")
    except Exception as e:  # torch.load's errors say little of what the file is
        raise ValueError(f"{path}: not a training checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(state, dict) or not {"config", "model", "step"} <= set(state):
        raise ValueError(f"{path}: not a training checkpoint (expected the config, model and step hmdtrack train "
                         f"writes)")
    config = TrainConfig(**state["config"])
    model = build_model(config)
    model.load_state_dict(state["model"])
    return model.eval(), config, state["step"]

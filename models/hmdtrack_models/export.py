# SPDX-License-Identifier: Apache-2.0
"""Encoder → ONNX → model package."""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
from pathlib import Path

import numpy as np
import torch
from hmdtrack.files import folder_built_beside

from . import package
from .encoder import ROLES, HeadsetEncoder, session_standardize, without_padding_taps

OPSET = 17
INT8_FILE = "encoder_int8.onnx"
CALIBRATION_FRAMES = 300  # real headset frames the int8 encoder's activation ranges are measured and judged on
# The int8 encoder's activation ranges: (name, onnxruntime CalibrationMethod, extra options), each tried,
# the one whose mu_y stays nearest the float encoder's kept (quantize_int8).
INT8_CALIBRATIONS = (("min-max", "MinMax", ()),
                     ("99.999th percentile", "Percentile", (("CalibPercentile", 99.999),)),
                     ("99.99th percentile", "Percentile", (("CalibPercentile", 99.99),)))
# Inputs are intensities in [0, 1] mapped to [-1, 1]: x = (p / p_max - 0.5) / 0.5.
DEFAULT_NORMALIZATION = {"mean": 0.5, "std": 0.5}


class SessionGraph(torch.nn.Module):
    """The deployed graph of a session-normalized encoder. Inputs: the three images, then per role the
    running means of the transformed image and of its square over the session's earlier frames
    ([1, 1, H, W] each), then their number n ([1]), then with a session reference each referenced role's
    reference ([1, 1, H, W]) and its weight w ([1]); outputs: mu_y, log sigma_y, then each role's
    transformed image (what the runtime adds to its running means after the run). Every frame of a batch
    is standardized with the same earlier statistics and itself (encoder.session_standardize)."""

    def __init__(self, encoder: HeadsetEncoder):
        super().__init__()
        self.encoder = encoder

    def forward(self, *tensors: torch.Tensor):
        images, frames = dict(zip(ROLES, tensors[:3])), tensors[9]
        stats = {r: (tensors[3 + 2 * k], tensors[4 + 2 * k]) for k, r in enumerate(ROLES)}
        referenced = self.encoder.session_reference
        reference = dict(zip(referenced, tensors[10:10 + len(referenced)]))
        weight = tensors[-1] if referenced else None
        h = {r: self.encoder.input_transform(images[r], r) for r in ROLES}
        x = {r: session_standardize(h[r], *stats[r], frames, self.encoder.session_floor, reference.get(r),
                                    weight if r in reference else None) for r in ROLES}
        mu, log_sigma = self.encoder.encode_standardized(x)
        return (mu, log_sigma, *(h[r] for r in ROLES))


def session_block(encoder: HeadsetEncoder) -> dict | None:
    """The manifest's `session` block of the encoder's graph (None: not session-normalized)."""
    if not encoder.session_normalization:
        return None
    return package.session_names(list(ROLES), encoder.session_reference)


def export_onnx(encoder: HeadsetEncoder, path: Path) -> None:
    """Exports E with named inputs (one per role) and outputs mu_y, log_sigma_y; batch size is dynamic. A
    session-normalized encoder is exported as its SessionGraph, with the names of `package.session_names`.
    The graph's convolutions carry only the kernel taps that reach their inputs (`without_padding_taps`)."""
    encoder = without_padding_taps(encoder).eval()
    dummy = tuple(torch.zeros(1, 1, *encoder.input_sizes[r]) for r in ROLES)
    inputs, outputs = list(ROLES), [package.MU_OUTPUT, package.LOG_SIGMA_OUTPUT]
    batched = [*ROLES, *outputs]
    graph: torch.nn.Module = encoder
    names = session_block(encoder)
    if names is not None:
        dummy = (*dummy, *(torch.zeros(1, 1, *encoder.input_sizes[r]) for r in ROLES for _ in range(2)),
                 torch.zeros(1))
        inputs += [names["inputs"][r][k] for r in ROLES for k in ("mean", "square")] + [names["frames"]]
        if "reference" in names:
            referenced = names["reference"]["inputs"]
            dummy = (*dummy, *(torch.zeros(1, 1, *encoder.input_sizes[r]) for r in referenced), torch.zeros(1))
            inputs += [referenced[r] for r in referenced] + [names["reference"]["weight"]]
        outputs += [names["inputs"][r]["transformed"] for r in ROLES]
        batched += [names["inputs"][r]["transformed"] for r in ROLES]
        graph = SessionGraph(encoder)
    with torch.no_grad():
        torch.onnx.export(graph, dummy, str(path), input_names=inputs, output_names=outputs,
                          dynamic_axes={name: {0: "batch"} for name in batched}, opset_version=OPSET,
                          do_constant_folding=True)


def with_session_statistics(model: Path, feeds: list[dict], session: dict,
                            image_names: dict[str, str], neutral: list[bool] | None = None) -> list[dict]:
    """Each feed of one session's frames (in order; role `r`'s image under `image_names[r]`) completed with
    the session statistics the runtime would feed with it: running means of each transformed image and
    its square over the earlier frames, and their number, and the session reference where the graph takes
    one (`neutral`: which frames were run during a neutral hold) — from the float graph's own transformed
    outputs, frame after frame."""
    import onnxruntime
    from hmdtrack.session import SessionStatistics

    if not feeds:
        return []
    graph = onnxruntime.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    stats = SessionStatistics(session, {r: feeds[0][name].shape for r, name in image_names.items()})
    out = []
    for k, feed in enumerate(feeds):
        full = {**feed, **stats.feed()}
        stats.add(graph.run(stats.outputs, full), neutral=bool(neutral[k]) if neutral is not None else False)
        out.append(full)
    return out


def quantize_int8(float_model: Path, out: Path, inputs: list[dict], calibration_recording: Path,
                  frames: int = CALIBRATION_FRAMES, session: dict | None = None) -> dict:
    """A statically quantized copy of the encoder (ONNX Runtime's quantization tools): QDQ format,
    int8 weights in 7 bits per output channel, uint8 activations whose ranges are measured on real headset
    frames of `calibration_recording`, preprocessed exactly as at run time (with `session`, the
    manifest's session block, each frame fed with the statistics of the recording so far), by the one of
    INT8_CALIBRATIONS whose mu_y stays nearest the float encoder's on other frames of it. Returns what
    was done."""
    import hmdtrack
    import onnx
    import onnxruntime
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    reader = hmdtrack.RecordingReader(str(calibration_recording))
    if reader.info.domain != "real":
        raise hmdtrack.Error(f"{calibration_recording}: --calibration-recording must be a real-domain recording "
                             f"(the int8 encoder runs on real headset frames), got domain '{reader.info.domain}'")
    spec = [{"role": i["role"], "name": i["name"], "width": i["width"], "height": i["height"],
             **i["normalization"]} for i in inputs]
    batches, neutral = [], []
    hold_end = reader.neutral_hold_end
    for frame in hmdtrack.HeadsetFrames(str(calibration_recording), spec):
        batches.append({i["name"]: frame["inputs"][i["role"]][None, None] for i in inputs})
        neutral.append(hold_end is not None and frame["timestamp"] < hold_end)
    if session is not None and session.get("reference") and not any(neutral):
        print(f"hmdtrack export: warning: {calibration_recording} has no neutral hold (metadata neutral_hold_end_ns): "
              f"the int8 encoder's ranges are measured with its referenced cameras centred on the session's mean, "
              f"not as the runtime centres them after a hold", file=sys.stderr)
    if session is not None:
        batches = with_session_statistics(float_model, batches, session, {i["role"]: i["name"] for i in inputs},
                                          neutral)
    if len(batches) < 10:
        raise hmdtrack.Error(f"{calibration_recording}: {len(batches)} complete headset frames; int8 calibration "
                             f"needs at least 10")
    pick = np.linspace(0, len(batches) - 1, min(frames, len(batches))).round().astype(int)
    # Ranges are measured on every other picked frame; the frames between judge them: the calibration
    # whose int8 mu_y stays nearest the float encoder's there is kept (its relative RMS error), chosen
    # without any labelled frame. Which is nearest depends on the encoder: with session 23's default, min-max
    # and the 99.999th percentile (0.063, 0.064), the 99.99th clipping too much (0.112; its manifest).
    fit, judge = pick[0::2], pick[1::2]
    floating = onnxruntime.InferenceSession(str(float_model), providers=["CPUExecutionProvider"])
    mu_name = floating.get_outputs()[0].name
    want = np.concatenate([floating.run([mu_name], batches[k])[0] for k in judge])

    class Frames(CalibrationDataReader):
        def __init__(self):
            self.it = iter(batches[k] for k in fit)

        def get_next(self):
            return next(self.it, None)

    pre = out.with_suffix(".pre.onnx")
    trial = out.with_suffix(".trial.onnx")
    errors = {}
    try:
        quant_pre_process(str(float_model), str(pre), skip_symbolic_shape=True)
        fixed = input_transform_nodes(onnx.load(str(pre)))
        # Weights in 7 bits (-64..64 per output channel, reduce_range), activations in 8. On x86 CPUs without
        # VNNI (AVX2, AVX-512F) ONNX Runtime multiplies uint8 activations by int8 weights with VPMADDUBSW,
        # which adds each pair of products into int16 with saturation: 2 x 255 x 127 exceeds 32,767, and
        # 2 x 255 x 64 = 32,640 does not, so 7-bit weights cannot saturate it. ONNX Runtime's quantization
        # docs (onnxruntime.ai/docs/performance/model-optimizations/quantization.html, "When to use reduce-range
        # and per-channel quantization?"): reduce_range "is designed for the U8S8 format on AVX2 and AVX512
        # (non-VNNI) machines to mitigate saturation issues", "generally" needed there with per_channel. On this
        # project's AVX2 machine the saturated sums were most of the int8 encoders' error: the width-32 VAE's
        # int8 mu_y 0.73 of its spread off the float encoder's with 8-bit weights and min-max ranges, where the
        # same QDQ graph computed in float is 0.068 off; with 7-bit weights the integer kernels give 0.072,
        # what the QDQ graph gives (models/README.md, session 21).
        for name, method, options in INT8_CALIBRATIONS:
            with contextlib.redirect_stdout(io.StringIO()):  # the percentile calibrator prints its ranges
                quantize_static(str(pre), str(trial), Frames(), quant_format=QuantFormat.QDQ, per_channel=True,
                                weight_type=QuantType.QInt8, activation_type=QuantType.QUInt8,
                                reduce_range=True, nodes_to_exclude=fixed,
                                calibrate_method=getattr(CalibrationMethod, method), extra_options=dict(options))
            quantized = onnxruntime.InferenceSession(str(trial), providers=["CPUExecutionProvider"])
            got = np.concatenate([quantized.run([mu_name], batches[k])[0] for k in judge])
            errors[name] = float(np.sqrt(np.mean((got - want) ** 2) / np.mean((want - want.mean(0)) ** 2)))
            if name == min(errors, key=errors.get):  # the first of equals, as `best` below names it
                trial.replace(out)
    finally:
        pre.unlink(missing_ok=True)
        trial.unlink(missing_ok=True)
    best = min(errors, key=errors.get)
    return {"format": "QDQ", "weights": "int8 in 7 bits (reduce_range), per channel",
            "activations": f"uint8, per tensor, {best}",
            "float": "the fixed input transform (log high-pass, standardization by modality or session)",
            # The recording's folder name and headset, not the path on the exporting machine.
            "calibration_recording": Path(calibration_recording).name, "calibration_headset": reader.info.headset_id,
            "calibration_frames": len(fit),
            "judged_on_frames": len(judge),
            "relative_rms_error_of_mu_y": {name: round(e, 5) for name, e in errors.items()}}


def input_transform_nodes(model) -> list[str]:
    """Names of the nodes of the encoder's fixed input transform (log high-pass, local contrast, per-pixel
    standardization): every node that depends only on the graph's inputs and constants, up to each
    branch's first convolution, where the learned network begins. They stay float in the int8 encoder:
    the high-pass leaves differences of a few hundredths of log intensity, which one 8-bit step of the
    log image's range (about 0.015) would blur."""
    initializers = {t.name: t for t in model.graph.initializer}
    fixed_values = {i.name for i in model.graph.input} | set(initializers)
    names = []
    for node in model.graph.node:  # topologically sorted (ONNX requires it)
        if not all(i in fixed_values for i in node.input if i):
            continue
        if node.op_type == "Conv":
            continue  # the first learned layer: from here on the network is quantized
        names.append(node.name)
        fixed_values.update(node.output)
    return names


def write_package(out: Path, encoder: HeadsetEncoder, A: np.ndarray, b: np.ndarray, *, name: str,
                  trained: bool, description: str, int8_calibration: Path | None = None) -> Path:
    """Writes a complete package (with an int8 encoder beside the float one when given a real
    recording to calibrate it on) and checks it with the C++ loader. Whole or not at all: the package is
    made in a folder of its own beside `out` and renamed to it once checked (hmdtrack.files.folder_built_beside), so
    that a refused calibration recording or an interrupted export leaves nothing at `out`, and two exports to the
    same `out` at once do not write into each other's files (the second to finish is refused at the rename)."""
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out}: already exists; refusing to overwrite it (give another --out)")
    with folder_built_beside(out) as partial:
        _write_package(partial, encoder, A, b, name=name, trained=trained, description=description,
                       int8_calibration=int8_calibration)
    return out


def _write_package(out: Path, encoder: HeadsetEncoder, A: np.ndarray, b: np.ndarray, *, name: str,
                   trained: bool, description: str, int8_calibration: Path | None) -> None:
    export_onnx(encoder, out / package.ENCODER_FILE)
    package.write_regressor(out, A, b)
    inputs = [{"role": r, "name": r, "height": encoder.input_sizes[r][0], "width": encoder.input_sizes[r][1],
               "normalization": dict(DEFAULT_NORMALIZATION)} for r in ROLES]
    producer = {"tool": "hmdtrack_models.export", "torch": torch.__version__, "opset": OPSET,
                "encoder": encoder.config()}
    int8_file = None
    session = session_block(encoder)
    if int8_calibration is not None:
        producer["int8"] = quantize_int8(out / package.ENCODER_FILE, out / INT8_FILE, inputs, int8_calibration,
                                         session=session)
        int8_file = INT8_FILE
    package.write_manifest(out, name=name, trained=trained, description=description, inputs=inputs,
                           y_dim=encoder.latent_dim, z_dim=A.shape[0], producer=producer, int8_file=int8_file,
                           session=session)
    import hmdtrack  # the C++ loader is the one validator of packages

    hmdtrack.ModelPackage.load(str(out))


def untrained(seed: int, input_size: int, base_width: int, kernel_size: int, z_dim: int = 256):
    """A freshly initialized encoder and regressor, as training would start from them."""
    torch.manual_seed(seed)
    size = (input_size, input_size)
    encoder = HeadsetEncoder({r: size for r in ROLES}, base_width=base_width, kernel_size=kernel_size)
    regressor = torch.nn.Linear(encoder.latent_dim, z_dim)  # A_{y→z} with its bias, eq. 9
    return encoder, regressor.weight.detach().numpy(), regressor.bias.detach().numpy()


def export_checkpoint(checkpoint: Path, out: Path, name: str, int8_calibration: Path | None = None) -> Path:
    """A trained package from a training checkpoint: the encoder and A_{y→z} (the decoder stays behind)."""
    from .train import load_checkpoint

    model, config, step = load_checkpoint(checkpoint)
    if model.encoder.session_median:
        raise ValueError(f"export: {checkpoint} centres {', '.join(model.encoder.session_median)} on the session's "
                         f"median (hmdtrack train --session-median, an experiment): the runtime keeps no running "
                         f"median, so no package can run it")
    with torch.no_grad():
        A, b = (t.double().numpy() for t in model.regressor())
    if config.labelled_real:
        kind = "diagnosis: the baseline trained on real frames with their ground-truth z (not §5.1's setting)"
    else:
        kind = "synthetic-only baseline (no real frames, no decoder)" if config.baseline else "tracking VAE (eq. 9)"
    sizes = config.input_sizes()
    mouth, eye = sizes["mouth"][0], sizes["eye_left"][0]
    inputs = f"{mouth}x{mouth} inputs" if mouth == eye else f"{mouth}x{mouth} mouth and {eye}x{eye} eye inputs"
    desc = (f"{kind}, {step} steps, {inputs}, encoder base width "
            f"{config.base_width}, kernel {config.kernel_size}; trained on {len(config.synthetic)} synthetic and "
            f"{len(config.real) if config.labelled_real or not config.baseline else 0} real recordings")
    return write_package(out, model.encoder, A, b, name=name, trained=True, description=desc,
                         int8_calibration=int8_calibration)


def export_main(args: argparse.Namespace) -> int:
    if args.int8 and args.calibration_recording is None:
        print("hmdtrack export: --int8 needs --calibration-recording DIR (real headset frames)", file=sys.stderr)
        return 2
    if args.checkpoint is not None:
        if args.init_seed is not None:
            print("hmdtrack export: give a CHECKPOINT or --init-seed N, not both", file=sys.stderr)
            return 2
        export_checkpoint(args.checkpoint, args.out, args.name, args.calibration_recording if args.int8 else None)
        if not args.quiet:
            print(f"wrote {args.out}", file=sys.stderr)  # stderr: a script's stdout stays its data
        return 0
    if args.init_seed is None:
        print("hmdtrack export: give a CHECKPOINT or --init-seed N", file=sys.stderr)
        return 2
    if args.int8:
        print("hmdtrack export: --int8 quantizes a trained encoder; give a CHECKPOINT", file=sys.stderr)
        return 2
    encoder, A, b = untrained(args.init_seed, args.input_size, args.base_width, args.kernel_size)
    desc = (f"UNTRAINED: random initialization (seed {args.init_seed}), {args.input_size}x{args.input_size} inputs, "
            f"base width {args.base_width}, kernel {args.kernel_size}. Its z is not meaningful.")
    write_package(args.out, encoder, A, b, name=args.name, trained=False, description=desc)
    if not args.quiet:
        print(f"wrote {args.out}", file=sys.stderr)
    return 0

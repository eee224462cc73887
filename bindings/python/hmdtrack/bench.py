# SPDX-License-Identifier: Apache-2.0
"""`hmdtrack bench`: rate, latency and overhead of the real-time tracker, against bare ONNX Runtime and
against a pure-Python peer pipeline on the same model and frames, and the same for the paper-size
encoder (docs/performance.md). Figures, not tests: run it on a quiet machine and read them together."""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ._core import Encoder, LiveTracker, ModelPackage, RecordingReader, Tracker

ROLES = ("mouth", "eye_left", "eye_right")


def encoder_gflop(onnx_path: str) -> float:
    """Multiply-adds ×2 of the encoder's convolutions and matrix products for one headset frame, from
    the ONNX graph with inferred shapes."""
    import onnx
    from onnx import numpy_helper, shape_inference

    model = shape_inference.infer_shapes(onnx.load(onnx_path))
    shapes = {}
    for vi in [*model.graph.value_info, *model.graph.output, *model.graph.input]:
        dims = [d.dim_value if d.dim_value > 0 else 1 for d in vi.type.tensor_type.shape.dim]
        shapes[vi.name] = dims
    weights = {t.name: numpy_helper.to_array(t).shape for t in model.graph.initializer}
    flop = 0
    for node in model.graph.node:
        if node.op_type in ("Conv", "ConvTranspose"):
            w = weights.get(node.input[1])
            out = shapes.get(node.output[0])
            if w is None or out is None:
                continue
            # w: [C_out, C_in/groups, kh, kw]; out: [N, C_out, H, W]
            flop += 2 * int(np.prod(out[1:])) * int(np.prod(w[1:]))
        elif node.op_type in ("Gemm", "MatMul"):
            # [..., M, K] x [K, N]: K multiply-adds per output element
            a_shape = weights.get(node.input[0]) or shapes.get(node.input[0])
            out = shapes.get(node.output[0])
            if a_shape is not None and out is not None:
                flop += 2 * int(np.prod(out)) * int(a_shape[-1])
    return flop / 1e9


def bare_encoder(package: ModelPackage, threads: int, int8: bool) -> Encoder:
    """The core's encoder with random inputs bound, for `_ort_only`."""
    enc = Encoder(package, intra_op_threads=threads, int8=int8)
    shapes = {i["role"]: (i["height"], i["width"]) for i in package.inputs}
    x = {r: np.random.default_rng(0).random(shapes[r], dtype=np.float32) for r in ROLES}
    enc.run(x["mouth"], x["eye_left"], x["eye_right"])  # binds the inputs
    return enc


def _ort_only(enc: Encoder, seconds: float, cpu: int | None) -> list[float]:
    """Bare ONNX Runtime: the core's encoder run back to back on bound input tensors, timed in C++
    (no Python, copy or result between runs), on `cpu` when the pipeline's inference thread was pinned
    to it (two CPUs of a shared machine need not be equally fast at a given moment): ms per run."""
    if cpu is None:
        return _bare_runs(enc, seconds)
    allowed = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {cpu})
    try:
        return _bare_runs(enc, seconds)
    finally:
        os.sched_setaffinity(0, allowed)


def _bare_runs(enc: Encoder, seconds: float) -> list[float]:
    enc.time_runs(5)
    times: list[float] = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(times) < 20:
        times.extend(enc.time_runs(10).tolist())
    return times


def _deterministic(recording: str, model: str, threads: int, int8: bool, seconds: float,
                   cpu: int | None) -> tuple[float, float, int | None]:
    """Headset frames per second of the whole pipeline, frames decoded up front, never dropping, the
    mean time of its encoder runs (ms) over the same window, and the CPU its inference thread ran on.
    The tracker's own counts: the figure is the pipeline's, not that of a Python loop taking every
    result (which would share the cores)."""
    live = LiveTracker.replay(recording, model, loop=True, preload=True, intra_op_threads=threads, int8=int8,
                              inference_cpu=cpu)
    live.start()
    for _ in range(10):
        live.next(5.0)
    s0, t0 = live.stats, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        time.sleep(0.05)
    s1, elapsed = live.stats, time.perf_counter() - t0
    live.stop()
    n = max(1, s1["results"] - s0["results"])
    return n / elapsed, (s1["encode_ns"] - s0["encode_ns"]) / n / 1e6, live.inference_cpu


def _realtime(recording: str, model: str, threads: int, int8: bool, seconds: float, speed: float,
              cpu: int | None) -> dict:
    live = LiveTracker.replay(recording, model, realtime=True, speed=speed, loop=True, preload=True,
                              intra_op_threads=threads, int8=int8, inference_cpu=cpu)
    live.start()
    latencies, n, t0 = [], 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        r = live.next(1.0)
        if r is not None:
            n += 1
            latencies.append(r.latency_ns / 1e6)
    elapsed = time.perf_counter() - t0
    live.stop()
    s = live.stats
    lat = np.array(latencies[len(latencies) // 10:] or [np.nan])  # past the first tenth: warm
    return {"realtime_rate_hz": n / elapsed, "realtime_drops": s["capture_dropped"] + s["pool_exhausted"],
            "realtime_late_frames": s["late"], "latency_ms_p50": float(np.percentile(lat, 50)),
            "latency_ms_p99": float(np.percentile(lat, 99))}


def _python_peer(recording: str, model: str, threads: int) -> Callable[[float], float]:
    """A Babble-style pure-Python pipeline on the same frames and model: OpenCV crop and resize,
    onnxruntime-python with the same thread count, numpy z = A y + b. Returns a function that runs
    it for a window of `seconds` and gives its headset frames per second."""
    import cv2
    import onnxruntime as ort

    package = ModelPackage.load(model)
    reader = RecordingReader(recording)
    sets = [r.frame_index for r in Tracker(recording, model)]
    cams = [reader.camera_for_role(r) for r in ROLES]
    images = [[reader.read_image(c, int(s[k])) for k, c in enumerate(cams)] for s in sets]
    inputs = {i["role"]: i for i in package.inputs}
    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = threads
    session = ort.InferenceSession(str(package.encoder_path()), opts, providers=["CPUExecutionProvider"])
    A = np.load(Path(model) / "regressor_A.npy")
    b = np.load(Path(model) / "regressor_b.npy")
    # A session-normalized encoder takes the session's running statistics and gives back what to add to
    # them (docs/model-package.md): numpy keeps them, as a Python integration would.
    import json

    from .session import SessionStatistics

    block = json.loads((Path(model) / "manifest.json").read_text()).get("session")
    stats = block and SessionStatistics(block, {r: (1, 1, inputs[r]["height"], inputs[r]["width"]) for r in ROLES})
    outputs = ["mu_y"] + (stats.outputs if stats else [])

    def step(frames):
        feed = {}
        for role, img in zip(ROLES, frames):
            spec = inputs[role]
            x = img.astype(np.float32) / (65535.0 if img.dtype == np.uint16 else 255.0)
            x = (x - spec["mean"]) / spec["std"]
            shrink = x.shape[1] >= spec["width"] and x.shape[0] >= spec["height"]
            x = cv2.resize(x, (spec["width"], spec["height"]),
                           interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
            feed[spec["name"]] = x[None, None]
        mu, *transformed = session.run(outputs, {**feed, **stats.feed()} if stats else feed)
        if stats:
            stats.add(transformed)  # no neutral hold: the peer times the work, a hold adds none to a frame's
        return A @ mu[0] + b

    for frames in images[:10]:
        step(frames)

    def window(seconds: float) -> float:
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds or n < 10:
            step(images[n % len(images)])
            n += 1
        return n / (time.perf_counter() - t0)

    return window


OVERHEAD_ROUNDS = 16  # bare ORT and the pipeline alternate: each ratio compares two adjacent windows


def _block(recording: str, model: str, threads: int, int8: bool, seconds: float, speed: float,
           peer: bool, cpu: int | None) -> dict:
    """One model's figures. The overhead ratio is the median over rounds of (pipeline time per frame /
    bare ORT mean) with the two measured one right after the other in each round, bare ORT on the CPU
    the pipeline ran its encoder on: on a shared machine bare ORT's own speed moves between seconds by
    as much as the whole overhead, so figures taken far apart do not compare. The speedup over the
    Python peer is paired the same way, its window right after bare ORT's. The same-window ratio
    divides the pipeline's time per frame by its own encoder runs' mean over the same window: what the
    pipeline adds beyond the encoder, immune to that drift (but blind to the encoder running slower
    inside the pipeline than bare, which the in-pipeline encoder time against bare ORT's shows)."""
    package = ModelPackage.load(model)
    peer_window = _python_peer(recording, model, threads) if peer else None
    bare = bare_encoder(package, threads, int8)
    ort_ms: list[float] = []
    rates, ratios, same_window, encode_ms, peer_fps, speedups = [], [], [], [], [], []
    for _ in range(OVERHEAD_ROUNDS):
        rate, encode, pinned = _deterministic(recording, model, threads, int8, seconds / OVERHEAD_ROUNDS, cpu)
        window = _ort_only(bare, seconds / OVERHEAD_ROUNDS, pinned)
        ort_ms += window
        rates.append(rate)
        encode_ms.append(encode)
        ratios.append((1000.0 / rate) / float(np.mean(window)))
        same_window.append((1000.0 / rate) / encode)
        if peer_window is not None:
            peer_fps.append(peer_window(seconds / OVERHEAD_ROUNDS))
            speedups.append(rate / peer_fps[-1])
    gflop = encoder_gflop(str(package.encoder_path()))  # the float graph: the int8 one does the same work
    p50 = float(np.percentile(ort_ms, 50))
    fps = float(np.median(rates))
    out = {"model": model, "encoder": "int8" if int8 else "float", "intra_op_threads": threads,
           "inference_cpu": pinned,
           "fps_deterministic": fps, "ort_only_ms_p50": p50, "ort_only_ms_mean": float(np.mean(ort_ms)),
           "overhead_ratio": float(np.median(ratios)), "overhead_ratio_rounds": ratios,
           "overhead_ratio_same_window": float(np.median(same_window)),
           "pipeline_encode_ms_mean": float(np.median(encode_ms)),
           "gflop_per_frame": gflop, "achieved_gflops": gflop / (p50 / 1e3)}
    out.update(_realtime(recording, model, threads, int8, seconds, speed, cpu))
    if peer_window is not None:
        out["python_peer_fps"] = float(np.median(peer_fps))
        out["speedup_vs_python_peer"] = float(np.median(speedups))
        out["speedup_vs_python_peer_rounds"] = speedups
    return out


def paper_size_package(folder: Path, calibration_recording: str) -> Path:
    """The paper's encoder (3 × 256², base width 64, kernel 4) with random weights, float and int8."""
    from hmdtrack_models.export import untrained, write_package

    encoder, A, b = untrained(0, 256, 64, 4)
    return write_package(folder / "paper-size", encoder, A, b, name="paper-size", trained=False,
                         description="UNTRAINED paper-size encoder for timing (3 x 256^2 inputs, base width 64)",
                         int8_calibration=Path(calibration_recording))


def bench_main(args) -> int:
    cpus = os.cpu_count() or 1
    # A small encoder runs best on one core fewer than there are: the other keeps capture, sync and
    # preprocessing off it (docs/performance.md). The paper-size one needs every core.
    threads = args.threads or max(1, cpus - 1)
    paper_threads = args.paper_threads or cpus
    report = {"machine": {"cpus": cpus}, "seconds_per_figure": args.seconds}
    report.update(_block(str(args.recording), str(args.model), threads, False, args.seconds, args.speed, True,
                         args.inference_cpu))
    if not args.no_paper_size:
        try:
            with tempfile.TemporaryDirectory() as tmp:
                print("bench: exporting and quantizing the paper-size encoder (random weights) ...", file=sys.stderr)
                pkg = str(paper_size_package(Path(tmp), str(args.recording)))
                report["paper_size"] = {
                    "float": _block(str(args.recording), pkg, paper_threads, False, args.seconds, args.speed, False,
                                    args.inference_cpu),
                    "int8": _block(str(args.recording), pkg, paper_threads, True, args.seconds, args.speed, False,
                                   args.inference_cpu),
                }
        except ImportError as e:
            report["paper_size"] = {"error": f"needs PyTorch and onnx to make the encoder ({e})"}
    if args.json:
        print(json.dumps(report))
    else:
        for line in _lines(report):
            print(line)
    return 0


def _lines(report: dict, prefix: str = "") -> list[str]:
    """The report for a reader: one `figure: value` line per number, nested figures by dotted name."""
    out = []
    for key, value in report.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out += _lines(value, name + ".")
        elif isinstance(value, float):
            out.append(f"{name}: {value:.4g}")
        else:
            out.append(f"{name}: {value}")
    return out


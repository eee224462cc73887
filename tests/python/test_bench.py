# SPDX-License-Identifier: Apache-2.0
"""`hmdtrack bench`: its FLOP count against the architecture worked out by hand, and the JSON it prints
(the figures themselves are measurements, quoted in docs/performance.md, not asserted)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("onnx")

from hmdtrack.bench import OVERHEAD_ROUNDS, encoder_gflop  # noqa: E402


def test_flop_count_of_the_default_encoder(default_model):
    # 64×64 inputs, kernel 3, widths 16,16,32,32,64,64,128,128; sides 32,16,8,4,2,1,1,1; three branches,
    # then two 384→256 heads. FLOP = 2 · multiply-adds. The exported graph's kernels carry only the taps that
    # reach their inputs (encoder.without_padding_taps): 2×2 of the sixth layer's over its 2×2 map, the centre
    # of the seventh's and eighth's over 1×1.
    sides = [32, 16, 8, 4, 2, 1, 1, 1]
    outs = [16, 16, 32, 32, 64, 64, 128, 128]
    taps = [9, 9, 9, 9, 9, 4, 1, 1]
    ins = [1, *outs[:-1]]
    conv = sum(2 * o * s * s * i * k for o, s, i, k in zip(outs, sides, ins, taps))
    heads = 2 * (2 * 384 * 256)
    # The log high-pass, when the model has one: its blur is two 64×64 by 64×64 matrix products.
    sigma = json.loads((default_model / "manifest.json").read_text())["producer"]["encoder"].get("highpass_sigma", 0)
    blur = 2 * (2 * 64 * 64 * 64) if sigma > 0 else 0
    assert encoder_gflop(str(default_model / "encoder.onnx")) == pytest.approx((3 * (conv + blur) + heads) / 1e9,
                                                                               rel=1e-9)


def test_bench_report_for_a_reader_is_a_line_per_figure():
    from hmdtrack.bench import _lines

    report = {"machine": {"cpus": 2}, "fps_deterministic": 3009.12345, "paper_size": {"int8": {"latency_ms_p99": 63.0}}}
    assert _lines(report) == ["machine.cpus: 2", "fps_deterministic: 3009", "paper_size.int8.latency_ms_p99: 63"]


def test_bench_prints_one_json_object(real_recording, default_model):
    p = subprocess.run([sys.executable, "-m", "hmdtrack", "bench", "--json", "--seconds", "0.3", "--no-paper-size",
                        "--model", str(default_model), "--recording", str(real_recording)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)
    for key in ("fps_deterministic", "ort_only_ms_p50", "overhead_ratio", "realtime_rate_hz", "realtime_drops",
                "latency_ms_p50", "latency_ms_p99", "python_peer_fps", "speedup_vs_python_peer", "gflop_per_frame",
                "achieved_gflops", "overhead_ratio_same_window", "pipeline_encode_ms_mean"):
        assert key in report, key
    assert report["fps_deterministic"] > 0 and report["latency_ms_p99"] >= report["latency_ms_p50"] > 0
    assert report["pipeline_encode_ms_mean"] > 0 and len(report["overhead_ratio_rounds"]) == OVERHEAD_ROUNDS
    assert len(report["speedup_vs_python_peer_rounds"]) == OVERHEAD_ROUNDS
    cpus = sorted(os.sched_getaffinity(0))  # the small model runs on one thread fewer than the CPUs, at least one
    assert report["inference_cpu"] == (cpus[-1] if report["intra_op_threads"] == 1 and len(cpus) > 1 else None)

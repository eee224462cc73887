#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Where the live tracker's time goes (docs/performance.md).

Deterministic replay: CPU time and context switches per headset frame of each of the tracker's
threads (hmdtrack-replay, -sync, -infer, from /proc/self/task/*/stat and status) over a window.
Real-time replay (--realtime): per second, the frames dropped and delivered late, and the slowest
results' stage timings. --pin: the overhead
as hmdtrack bench measures it, in alternate rounds with the inference thread placed by the OS
(inference_cpu=-1) and pinned alone on a CPU (the default), with the encoder's time in the pipeline
against bare ONNX Runtime's.
Usage: .venv/bin/python scripts/tracker_threads.py [--realtime | --pin] [--threads 1] [--seconds 4]"""

import argparse
import os
import time

import hmdtrack
import numpy as np
from hmdtrack import bench


def thread_cpu_s() -> dict[str, float]:
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for tid in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{tid}/comm") as f:
            name = f.read().strip()
        with open(f"/proc/self/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        out[f"{name} ({tid})"] = (int(fields[11]) + int(fields[12])) / tick  # utime + stime
    return out


def switches() -> dict[str, tuple[int, int]]:
    """Voluntary (it slept) and involuntary (it was preempted) context switches of each thread."""
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                name = f.read().strip()
            with open(f"/proc/self/task/{tid}/status") as f:
                fields = dict(line.split(":\t", 1) for line in f.read().splitlines() if ":\t" in line)
        except FileNotFoundError:  # the thread has just ended
            continue
        out[f"{name} ({tid})"] = (int(fields["voluntary_ctxt_switches"]), int(fields["nonvoluntary_ctxt_switches"]))
    return out


def pin_compare(args) -> None:
    """As hmdtrack bench measures the overhead, for both placements: a deterministic window, then bare
    ONNX Runtime on the CPU the inference thread ran on (the OS's choice when unpinned)."""
    bare = bench.bare_encoder(hmdtrack.ModelPackage.load(args.model), args.threads, False)
    rows = {"none": [], "auto": []}
    for _ in range(8):
        for placement, cpu in (("none", -1), ("auto", None)):
            rate, encode_ms, pinned = bench._deterministic(args.recording, args.model, args.threads, False,
                                                           args.seconds / 16, cpu)
            bare_ms = float(np.mean(bench._ort_only(bare, args.seconds / 16, pinned)))
            rows[placement].append((1000 / rate / bare_ms, encode_ms / bare_ms, 1000 / rate / encode_ms))
    for placement, r in rows.items():
        ratio, encoder, same = np.median(np.array(r), axis=0)
        print(f"inference_cpu={placement:4s}  overhead {ratio:.3f}  encoder in the pipeline / bare {encoder:.3f}  "
              f"same-window {same:.3f}  (medians of 8 rounds)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recording", default="tests/fixtures/sim-real")
    ap.add_argument("--model", default="models/default")
    ap.add_argument("--threads", type=int, default=1, help="ONNX Runtime intra-op threads")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--pin", action="store_true")
    args = ap.parse_args()
    if args.pin:
        pin_compare(args)
        return
    live = hmdtrack.LiveTracker.replay(args.recording, args.model, realtime=args.realtime, loop=True, preload=True,
                                       intra_op_threads=args.threads)
    if not args.realtime:
        live.start()
        time.sleep(0.3)
        c0, w0, n0, t0 = thread_cpu_s(), switches(), live.stats["results"], time.perf_counter()
        time.sleep(args.seconds)
        c1, w1, n1, t1 = thread_cpu_s(), switches(), live.stats["results"], time.perf_counter()
        live.stop()
        n = n1 - n0
        print(f"{(t1 - t0) / n * 1e6:.1f} us per headset frame, wall; inference thread on CPU {live.inference_cpu}")
        for name, cpu in c1.items():
            used = cpu - c0.get(name, cpu)
            if used > 0.01:
                (v0, i0), (v1, i1) = w0.get(name, (0, 0)), w1.get(name, (0, 0))
                print(f"  {name:24s} {used / n * 1e6:7.1f} us CPU per frame ({used / (t1 - t0) * 100:.0f} % of a "
                      f"core), switches per frame: {(v1 - v0) / n:.2f} slept, {(i1 - i0) / n:.2f} preempted")
        return
    live.start()
    t0 = last = time.perf_counter()
    slow = []
    while time.perf_counter() - t0 < args.seconds:
        r = live.next(1.0)
        now = time.perf_counter()
        if r is not None:
            slow.append((r.latency_ns, round(now - t0, 2), r.encode_ns, r.preprocess_ns, r.sync_ns))
        if now - last >= 1.0:
            s = live.stats
            print(f"t={now - t0:4.1f} s  dropped {s['capture_dropped'] + s['pool_exhausted']}  late {s['late']}")
            last = now
    live.stop()
    print("slowest results: t, latency / encode / preprocess / sync ms")
    for lat, t, enc, pre, sync in sorted(slow, reverse=True)[:8]:
        print(f"  {t:5.2f} s  {lat / 1e6:6.1f} / {enc / 1e6:6.2f} / {pre / 1e6:5.2f} / {sync / 1e6:5.2f}")


if __name__ == "__main__":
    main()

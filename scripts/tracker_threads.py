#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Where the live tracker's time goes (docs/performance.md).

Deterministic replay: CPU time per headset frame of each of the tracker's threads (hmdtrack-replay,
-sync, -infer, from /proc/self/task/*/stat) over a window. Real-time replay (--realtime): per second,
the frames dropped and delivered late, and the slowest results' stage timings. --pin: deterministic
windows alternately free and with hmdtrack-infer pinned alone on CPU 0 (every other thread on CPU 1),
each with the pipeline's time per frame against its own encoder runs (the same-window overhead).
Usage: .venv/bin/python scripts/tracker_threads.py [--realtime | --pin] [--threads 1] [--seconds 4]"""

import argparse
import os
import time

import hmdtrack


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


def pin_compare(args) -> None:
    for _ in range(4):
        for pin in (False, True):
            live = hmdtrack.LiveTracker.replay(args.recording, args.model, loop=True, preload=True,
                                               intra_op_threads=args.threads)
            live.start()
            for _ in range(10):
                live.next(5.0)
            if pin:
                for tid in os.listdir("/proc/self/task"):
                    with open(f"/proc/self/task/{tid}/comm") as f:
                        os.sched_setaffinity(int(tid), {0} if f.read().strip() == "hmdtrack-infer" else {1})
            time.sleep(0.2)
            s0, t0 = live.stats, time.perf_counter()
            time.sleep(args.seconds / 8)
            s1, t1 = live.stats, time.perf_counter()
            live.stop()
            os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
            frame = (t1 - t0) / (s1["results"] - s0["results"]) * 1e6
            encode = (s1["encode_ns"] - s0["encode_ns"]) / (s1["results"] - s0["results"]) / 1e3
            print(f"pinned {pin!s:5}  {frame:6.1f} us per frame, encoder {encode:6.1f} us, "
                  f"same-window {frame / encode:.3f}")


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
        c0, n0, t0 = thread_cpu_s(), live.stats["results"], time.perf_counter()
        time.sleep(args.seconds)
        c1, n1, t1 = thread_cpu_s(), live.stats["results"], time.perf_counter()
        live.stop()
        n = n1 - n0
        print(f"{(t1 - t0) / n * 1e6:.1f} us per headset frame, wall")
        for name, cpu in c1.items():
            used = cpu - c0.get(name, cpu)
            if used > 0.01:
                print(f"  {name:24s} {used / n * 1e6:7.1f} us CPU per frame ({used / (t1 - t0) * 100:.0f} % of a core)")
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

#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Where a package's encoder spends its time, by operator type: ONNX Runtime's own profiler (one thread, the CPU
provider) over runs on random inputs, each type's kernel time per run and its share (docs/performance.md). The
profiler's own cost inflates every node alike, so the shares are what to read, not the sum; `time_encoder.py`
gives the encoder's real time.
Usage: .venv/bin/python scripts/profile_encoder.py PACKAGE [--int8] [--runs 300] [--top 12]"""

import argparse
import collections
import json
import os
import tempfile

import hmdtrack
import numpy as np
import onnxruntime as ort


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("package")
    ap.add_argument("--int8", action="store_true", help="the package's int8 encoder instead of its float one")
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--top", type=int, default=12, help="operator types listed (the rest summed)")
    args = ap.parse_args()
    package = hmdtrack.ModelPackage.load(args.package)
    path = package.encoder_path(args.int8)
    with tempfile.TemporaryDirectory() as tmp:
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.enable_profiling = True
        options.profile_file_prefix = os.path.join(tmp, "profile")
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        rng = np.random.default_rng(0)
        # Every input at its shape (a free dimension as 1), values in (0.5, 1.5): images and session statistics
        # alike, so that the log and the divisions see positive numbers; the time does not depend on them.
        feeds = {i.name: rng.random([d if isinstance(d, int) else 1 for d in i.shape], dtype=np.float32) + 0.5
                 for i in session.get_inputs()}
        for _ in range(args.runs):
            session.run(None, feeds)
        with open(session.end_profiling()) as f:
            events = json.load(f)
    per_type: collections.Counter = collections.Counter()
    nodes: collections.Counter = collections.Counter()
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            per_type[e["args"]["op_name"]] += e["dur"]
            nodes[e["args"]["op_name"]] += 1
    total = sum(per_type.values())
    print(f"{path}: {total / args.runs:.1f} us per run in kernels (profiled), {sum(nodes.values()) // args.runs} nodes")
    ranked = per_type.most_common()
    for op, us in ranked[: args.top]:
        print(f"  {op:24s} {us / args.runs:8.1f} us  {100 * us / total:5.1f} %  {nodes[op] // args.runs:3d} nodes")
    rest = sum(us for _, us in ranked[args.top:])
    if rest:
        print(f"  {'(the rest)':24s} {rest / args.runs:8.1f} us  {100 * rest / total:5.1f} %")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Bare ONNX Runtime time of model packages' encoders (docs/performance.md): Encoder.time_runs, back
to back on bound inputs, p50 and mean over 1,000 runs per package, encoder (float, and int8 with --int8) and
thread count.
Usage: .venv/bin/python scripts/time_encoder.py PACKAGE [PACKAGE ...] [--threads 1 2] [--int8]"""

import argparse

import hmdtrack
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("packages", nargs="+")
    ap.add_argument("--threads", type=int, nargs="+", default=[1])
    ap.add_argument("--int8", action="store_true", help="time each package's int8 encoder too")
    args = ap.parse_args()
    for path in args.packages:
        package = hmdtrack.ModelPackage.load(path)
        if args.int8 and not package.has_int8:
            raise SystemExit(f"{path}: --int8, but the package has no int8 encoder")
        shapes = {i["role"]: (i["height"], i["width"]) for i in package.inputs}
        x = [np.random.default_rng(0).random(shapes[r], dtype=np.float32) for r in hmdtrack.ROLES]
        for threads in args.threads:
            for int8 in (False, True) if args.int8 else (False,):
                encoder = hmdtrack.Encoder(package, intra_op_threads=threads, int8=int8)
                encoder.run(*x)  # binds the inputs
                encoder.time_runs(50)
                ms = np.concatenate([encoder.time_runs(200) for _ in range(5)])
                kind = "int8" if int8 else "float"
                print(f"{path}  {kind}, {threads} thread(s): p50 {np.median(ms):.3f} ms, mean {ms.mean():.3f} ms")


if __name__ == "__main__":
    main()

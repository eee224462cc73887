#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Time the C++ Preprocessor (crop, resample, normalize into an encoder input) on random gray8 images
of a few camera sizes, through the Python binding (its call and the output array included).
Usage: .venv/bin/python scripts/bench_preprocess.py [--model models/default] [--sizes 96 128 400 640]"""

import argparse
import time

import hmdtrack
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", default="models/default")
    ap.add_argument("--sizes", type=int, nargs="+", default=[96, 128, 400, 640])
    ap.add_argument("--runs", type=int, default=3000)
    args = ap.parse_args()
    package = hmdtrack.ModelPackage.load(args.model)
    side = package.inputs[0]["width"]
    for size in args.sizes:
        image = (np.random.default_rng(0).random((size, size)) * 255).astype(np.uint8)
        pre = hmdtrack.Preprocessor(package, "mouth", size, size)
        for _ in range(100):
            pre.run(image)
        t0 = time.perf_counter()
        for _ in range(args.runs):
            pre.run(image)
        print(f"{size}x{size} -> {side}x{side}: {(time.perf_counter() - t0) / args.runs * 1e6:.1f} us per image")


if __name__ == "__main__":
    main()

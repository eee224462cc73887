# SPDX-License-Identifier: Apache-2.0
"""The ``hmdtrack`` command line: thin wrappers over the C++ core (ARCHITECTURE.md, "One command line")."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import Error, Tracker, onnxruntime_version, version

PREVIEW_DIMS = 4  # z values shown per row by `run`


def _run(args: argparse.Namespace) -> int:
    tracker = Tracker(str(args.recording), str(args.model), intra_op_threads=args.threads)
    if not tracker.model_trained:
        print(f"note: model '{tracker.model_name}' is an untrained model (random weights): z is not meaningful yet",
              file=sys.stderr)
    out = None
    if args.out is not None:
        out = open(args.out, "w", encoding="utf-8")  # noqa: SIM115 - closed in finally
    try:
        started = time.perf_counter()
        first = True
        for result in tracker:
            z = result.z
            if out is not None:
                if first:
                    out.write("#timestamp [ns]," + ",".join(f"z{i}" for i in range(len(z))) + "\n")
                out.write(f"{result.timestamp}," + ",".join(f"{v:.9g}" for v in z) + "\n")
            if not args.quiet:
                preview = " ".join(f"{v:+.4f}" for v in z[:PREVIEW_DIMS])
                print(f"{result.timestamp} z[0:{PREVIEW_DIMS}]= {preview}")
            first = False
        elapsed = time.perf_counter() - started
    finally:
        if out is not None:
            out.close()
    s = tracker.stats
    sync = s["sync"]
    dropped = sum(sync["unmatched"]) + sum(sync["out_of_order"]) + sum(sync["flushed"])
    rate = s["results"] / elapsed if elapsed > 0 else 0.0
    print(
        f"frames in: {s['frames_in']}  headset frames out: {s['results']}  dropped: {dropped} "
        f"(unmatched {sync['unmatched']}, out of order {sync['out_of_order']}, left at end {sync['flushed']})  "
        f"max skew: {sync['max_abs_skew_ns'] / 1e6:.3f} ms  rate: {rate:.1f} Hz (deterministic replay)",
        file=sys.stderr if args.quiet else sys.stdout,
    )
    return 0


def _export(args: argparse.Namespace) -> int:
    try:
        from hmdtrack_models.export import export_main
    except ImportError as e:  # torch is an optional dependency
        print(f"hmdtrack export needs PyTorch and onnx (pip install 'hmdtrack[models]'): {e}", file=sys.stderr)
        return 2
    return export_main(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hmdtrack", description=__doc__)
    parser.add_argument("--version", action="store_true", help="print hmdtrack and ONNX Runtime versions")
    sub = parser.add_subparsers(dest="command")

    run = sub.add_parser("run", help="track a recording: one z per headset frame")
    run.add_argument("--recording", type=Path, required=True, help="recording folder (docs/recording-format.md)")
    run.add_argument("--model", type=Path, required=True, help="model package folder (docs/model-package.md)")
    run.add_argument("--out", type=Path, help="write '#timestamp [ns],z0..' rows to this CSV file")
    run.add_argument("--threads", type=int, default=0, help="ONNX Runtime intra-op threads (0: its default)")
    run.add_argument("--quiet", action="store_true", help="no per-frame rows on stdout")
    run.set_defaults(func=_run)

    export = sub.add_parser("export", help="write a model package from an encoder (needs PyTorch)")
    export.add_argument("checkpoint", nargs="?", type=Path,
                        help="training checkpoint (the training issue); omit with --init-seed")
    export.add_argument("--out", type=Path, required=True, help="package folder to create")
    export.add_argument("--init-seed", type=int,
                        help="export a freshly initialized, untrained encoder with this seed")
    export.add_argument("--input-size", type=int, default=64, help="encoder input side in pixels (untrained)")
    export.add_argument("--base-width", type=int, default=16, help="channels of the first conv layer (untrained)")
    export.add_argument("--kernel-size", type=int, default=3, help="conv kernel size (untrained)")
    export.add_argument("--name", default="default")
    export.set_defaults(func=_export)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        print(f"hmdtrack {version()}")
        print(f"ONNX Runtime {onnxruntime_version()}")
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except Error as e:
        print(f"hmdtrack {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"hmdtrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

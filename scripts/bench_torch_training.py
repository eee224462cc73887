# SPDX-License-Identifier: Apache-2.0
"""Training-step speed of the headset encoder under the installed PyTorch (docs/performance.md).

One step = forward of E on a batch of headset frames, an L2 loss on mu_y, backward, Adam update: the
encoder's share of a §5.1 training step (the decoder comes with the training issue).

    .venv/bin/python scripts/bench_torch_training.py [--batch 16] [--steps 10] [--threads N]

To compare with the reference BLAS, put Debian's libblas3/liblapack3 first on the library path:
    LD_LIBRARY_PATH=/usr/lib/x86_64-linux-gnu/blas:/usr/lib/x86_64-linux-gnu/lapack .venv/bin/python ...
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time

import torch
from hmdtrack_models.encoder import ROLES, HeadsetEncoder
from hmdtrack_models.train import blas_threads, limited_threads

CONFIGS = {
    "default": {"side": 64, "base_width": 16, "kernel_size": 3},
    "paper": {"side": 256, "base_width": 64, "kernel_size": 4},
}


def steps_per_second(name: str, batch: int, steps: int) -> float:
    c = CONFIGS[name]
    torch.manual_seed(0)
    enc = HeadsetEncoder({r: (c["side"], c["side"]) for r in ROLES}, base_width=c["base_width"],
                         kernel_size=c["kernel_size"])
    opt = torch.optim.Adam(enc.parameters(), lr=1e-4)
    x = [torch.randn(batch, 1, c["side"], c["side"]) for _ in ROLES]
    target = torch.randn(batch, 256)

    def step():
        opt.zero_grad()
        mu, log_sigma = enc(*x)
        loss = ((mu - target) ** 2).mean() + 1e-3 * log_sigma.pow(2).mean()
        loss.backward()
        opt.step()

    step()  # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--configs", nargs="+", default=list(CONFIGS))
    p.add_argument("--threads", type=int,
                   help="threads of torch and of its BLAS library each, as hmdtrack train --threads (default: "
                        "torch's own, Debian's build starting with 1, and the BLAS library's)")
    args = p.parse_args()
    with limited_threads(args.threads) if args.threads else contextlib.nullcontext():
        out = {"torch": torch.__version__, "threads": torch.get_num_threads(),
               "blas_threads": blas_threads(),
               "batch": args.batch, "mkldnn": torch.backends.mkldnn.is_available()}
        for name in args.configs:
            out[f"{name}_steps_per_s"] = round(steps_per_second(name, args.batch, args.steps), 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

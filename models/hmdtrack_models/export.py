# SPDX-License-Identifier: Apache-2.0
"""Encoder → ONNX → model package."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from . import package
from .encoder import ROLES, HeadsetEncoder

OPSET = 17
# Inputs are intensities in [0, 1] mapped to [-1, 1]: x = (p / p_max - 0.5) / 0.5.
DEFAULT_NORMALIZATION = {"mean": 0.5, "std": 0.5}


def export_onnx(encoder: HeadsetEncoder, path: Path) -> None:
    """Exports E with named inputs (one per role) and outputs mu_y, log_sigma_y; batch size is dynamic."""
    encoder = encoder.eval()
    dummy = tuple(torch.zeros(1, 1, *encoder.input_sizes[r]) for r in ROLES)
    axes = {name: {0: "batch"} for name in (*ROLES, package.MU_OUTPUT, package.LOG_SIGMA_OUTPUT)}
    with torch.no_grad():
        torch.onnx.export(encoder, dummy, str(path), input_names=list(ROLES),
                          output_names=[package.MU_OUTPUT, package.LOG_SIGMA_OUTPUT],
                          dynamic_axes=axes, opset_version=OPSET, do_constant_folding=True)


def write_package(out: Path, encoder: HeadsetEncoder, A: np.ndarray, b: np.ndarray, *, name: str,
                  trained: bool, description: str) -> Path:
    """Writes a complete package and checks it with the C++ loader."""
    out.mkdir(parents=True, exist_ok=False)
    export_onnx(encoder, out / package.ENCODER_FILE)
    package.write_regressor(out, A, b)
    inputs = [{"role": r, "name": r, "height": encoder.input_sizes[r][0], "width": encoder.input_sizes[r][1],
               "normalization": dict(DEFAULT_NORMALIZATION)} for r in ROLES]
    producer = {"tool": "hmdtrack_models.export", "torch": torch.__version__, "opset": OPSET,
                "encoder": encoder.config()}
    package.write_manifest(out, name=name, trained=trained, description=description, inputs=inputs,
                           y_dim=encoder.latent_dim, z_dim=A.shape[0], producer=producer)
    import hmdtrack  # the C++ loader is the one validator of packages

    hmdtrack.ModelPackage.load(str(out))
    return out


def untrained(seed: int, input_size: int, base_width: int, kernel_size: int, z_dim: int = 256):
    """A freshly initialized encoder and regressor, as training would start from them."""
    torch.manual_seed(seed)
    size = (input_size, input_size)
    encoder = HeadsetEncoder({r: size for r in ROLES}, base_width=base_width, kernel_size=kernel_size)
    regressor = torch.nn.Linear(encoder.latent_dim, z_dim)  # A_{y→z} with its bias, eq. 9
    return encoder, regressor.weight.detach().numpy(), regressor.bias.detach().numpy()


def export_checkpoint(checkpoint: Path, out: Path, name: str) -> Path:
    """A trained package from a training checkpoint: the encoder and A_{y→z} (the decoder stays behind)."""
    from .train import load_checkpoint

    model, config, step = load_checkpoint(checkpoint)
    with torch.no_grad():
        A, b = (t.double().numpy() for t in model.regressor())
    kind = "synthetic-only baseline (no real frames, no decoder)" if config.baseline else "tracking VAE (eq. 9)"
    desc = (f"{kind}, {step} steps, {config.input_size}x{config.input_size} inputs, encoder base width "
            f"{config.base_width}, kernel {config.kernel_size}; trained on {len(config.synthetic)} synthetic and "
            f"{0 if config.baseline else len(config.real)} real recordings")
    return write_package(out, model.encoder, A, b, name=name, trained=True, description=desc)


def export_main(args: argparse.Namespace) -> int:
    if args.checkpoint is not None:
        if args.init_seed is not None:
            print("hmdtrack export: give a CHECKPOINT or --init-seed N, not both", file=sys.stderr)
            return 2
        export_checkpoint(args.checkpoint, args.out, args.name)
        print(f"wrote {args.out}")
        return 0
    if args.init_seed is None:
        print("hmdtrack export: give a CHECKPOINT or --init-seed N", file=sys.stderr)
        return 2
    encoder, A, b = untrained(args.init_seed, args.input_size, args.base_width, args.kernel_size)
    desc = (f"UNTRAINED: random initialization (seed {args.init_seed}), {args.input_size}x{args.input_size} inputs, "
            f"base width {args.base_width}, kernel {args.kernel_size}. Its z is not meaningful.")
    write_package(args.out, encoder, A, b, name=args.name, trained=False, description=desc)
    print(f"wrote {args.out}")
    return 0

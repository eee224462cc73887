# SPDX-License-Identifier: Apache-2.0
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "tests" / "fixtures"
SIM_REAL = FIXTURES / "sim-real"
SIM_SYNTHETIC = FIXTURES / "sim-synthetic"
DEFAULT_MODEL = REPO / "models" / "default"



@pytest.fixture
def real_recording() -> Path:
    return SIM_REAL


@pytest.fixture
def synthetic_recording() -> Path:
    return SIM_SYNTHETIC


@pytest.fixture
def default_model() -> Path:
    return DEFAULT_MODEL


def copy_tree(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def without_hold(recording: Path, dst: Path) -> Path:
    """A copy of a recording at `dst` that has no neutral hold: its metadata `neutral_hold_end_ns` taken out
    (the frames are as they were, the face at rest in the first ones)."""
    rec = copy_tree(recording, dst)
    yaml = rec / "hmdtrack.yaml"
    lines = yaml.read_text().splitlines(keepends=True)
    kept = [line for line in lines if not line.lstrip().startswith("neutral_hold_end_ns:")]
    assert len(kept) == len(lines) - 1, f"{yaml}: no neutral_hold_end_ns to take out"
    yaml.write_text("".join(kept))
    return rec


def package_with_manifest(package: Path, dst: Path, change) -> Path:
    """A copy of a model package at `dst` whose manifest.json `change` (a function of the parsed manifest)
    has edited in place."""
    import json

    pkg = copy_tree(package, dst)
    manifest = json.loads((pkg / "manifest.json").read_text())
    change(manifest)
    (pkg / "manifest.json").write_text(json.dumps(manifest))
    return pkg

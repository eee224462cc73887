# SPDX-License-Identifier: Apache-2.0
from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "tests" / "fixtures"
PATTERN_REAL = FIXTURES / "pattern-real"
DEFAULT_MODEL = REPO / "models" / "default"

sys.path.insert(0, str(REPO / "tests" / "tools"))


@pytest.fixture
def pattern_recording() -> Path:
    return PATTERN_REAL


@pytest.fixture
def default_model() -> Path:
    return DEFAULT_MODEL


def copy_tree(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst

# SPDX-License-Identifier: Apache-2.0
"""The repository's scripts/ as modules, for the tests of the diagnoses they compute."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def script(name: str):
    """scripts/NAME.py as a module."""
    path = Path(__file__).resolve().parents[2] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module

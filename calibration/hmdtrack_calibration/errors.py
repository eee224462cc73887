# SPDX-License-Identifier: Apache-2.0
"""The one error type of the calibration tool: what went wrong, and where (file, field, camera)."""

from __future__ import annotations


class CalibrationError(ValueError):
    """Bad input or a problem that cannot be solved from the data given (too few or degenerate views)."""

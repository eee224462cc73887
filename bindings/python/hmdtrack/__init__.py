# SPDX-License-Identifier: Apache-2.0
"""hmdtrack: headset IR cameras to a Deep Appearance Model's avatar code z (Lombardi et al. 2018, §5.1).

Everything here is the C++ core (``hmdtrack._core``); Python adds the command line (``hmdtrack.cli``)
and results by callback on a Python thread (``LiveTracker.on_result``, ``hmdtrack.dispatch``).
"""

from ._core import (
    CameraInfo,
    Encoder,
    Error,
    HeadsetCalibration,
    HeadsetFrames,
    LiveResult,
    LiveTracker,
    ModelPackage,
    Preprocessor,
    Recorder,
    RecordingInfo,
    RecordingReader,
    RecordingWriter,
    Tracker,
    TrackResult,
    onnxruntime_version,
    tolerance_for_rate,
    version,
)
from .dispatch import ResultDispatcher, on_result

LiveTracker.on_result = on_result  # results by callback, on a Python thread (hmdtrack.dispatch)

__version__ = version()

ROLES = ("mouth", "eye_left", "eye_right")
"""Camera roles in the order the encoder's branches take them (paper §5.1: H^m, H^l, H^r)."""

__all__ = [
    "ROLES",
    "CameraInfo",
    "Encoder",
    "Error",
    "HeadsetCalibration",
    "HeadsetFrames",
    "LiveResult",
    "LiveTracker",
    "ModelPackage",
    "Preprocessor",
    "Recorder",
    "RecordingInfo",
    "RecordingReader",
    "RecordingWriter",
    "ResultDispatcher",
    "TrackResult",
    "Tracker",
    "__version__",
    "onnxruntime_version",
    "tolerance_for_rate",
    "version",
]

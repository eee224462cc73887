# SPDX-License-Identifier: Apache-2.0
"""The headset simulator: recordings with known ground truth for both modalities (docs/simulator.md).

A stand-in for a capture session, faithful where the method of §5.1 cares: two modalities with a real
appearance gap seen through the same camera geometry, unpaired expression sequences from one
distribution, per-session headset slip, real camera models and real capture artifacts. Numpy and
OpenCV only (no PyTorch).
"""

SIMULATOR_VERSION = "1"

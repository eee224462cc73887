# SPDX-License-Identifier: Apache-2.0
"""The headset-extrinsics tool (`hmdtrack calibrate ...`, docs/calibration.md).

Where each headset camera sits on the head and in the capture rig, how sure that is, the crop box
each camera gives the encoder, and the synthetic headset views of §5.1 rendered from rig images.
"""

from .errors import CalibrationError

__all__ = ["CalibrationError"]

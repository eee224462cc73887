# SPDX-License-Identifier: Apache-2.0
"""Camera intrinsics from views of a planar board (Zhang 2000, as OpenCV's calibrateCamera does it).

Views whose reprojection error stands out are rejected and the calibration repeated; the standard
deviations of the parameters come from OpenCV's estimate (the inverse of JᵀJ scaled by the residual
variance). Too few views, or views that do not constrain the focal length (all board orientations
alike), are named errors rather than a calibration that only looks fine.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .boards import MIN_CORNERS, Board, Detection
from .errors import CalibrationError
from .geometry import exp_so3

MIN_VIEWS = 4
MIN_TILT_SPREAD_DEG = 5.0   # smallest spread of board normals that still fixes the focal length
MAX_FOCAL_SIGMA = 0.02      # relative σ of fx, fy beyond which the views are called degenerate

DIST_MODELS = {"radtan4": 4, "radtan5": 5}


@dataclass
class IntrinsicsResult:
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    rms: float
    sigma: dict
    views_used: list[str]
    views_rejected: dict[str, str]           # view -> why
    per_view_rms: dict[str, float]
    rvecs: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    tvecs: dict[str, np.ndarray] = field(repr=False, default_factory=dict)

    def as_json(self) -> dict:
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        return {"width": self.width, "height": self.height, "rms": self.rms, "fx": fx, "fy": fy, "cx": cx, "cy": cy,
                "dist": [float(v) for v in self.dist], "sigma": self.sigma, "views_used": len(self.views_used),
                "views_rejected": len(self.views_rejected), "rejected": self.views_rejected,
                "per_view_rms": self.per_view_rms}


def calibrate_intrinsics(views: dict[str, Detection], board: Board, size: tuple[int, int], *,
                         dist_model: str = "radtan4", reject_factor: float = 3.0) -> IntrinsicsResult:
    """views: name -> corners found; size: (width, height)."""
    if dist_model not in DIST_MODELS:
        raise CalibrationError(f"--dist-model {dist_model!r}: expected one of {sorted(DIST_MODELS)}")
    corners = board.corners
    # Views without the board are not counted; views with a few corners are rejected.
    rejected = {name: f"{len(d)} corners (fewer than {MIN_CORNERS})" for name, d in views.items()
                if 0 < len(d) < MIN_CORNERS}
    usable = {name: d for name, d in views.items() if len(d) >= MIN_CORNERS}
    flags = cv2.CALIB_FIX_K3 if dist_model == "radtan4" else 0
    for _round in range(5):
        if len(usable) < MIN_VIEWS:
            raise CalibrationError(
                f"too few views: {len(usable)} with the board found (need at least {MIN_VIEWS}; "
                f"{len(views)} given, {sum(len(d) == 0 for d in views.values())} without the board, "
                f"{len(rejected)} rejected)")
        names = list(usable)
        obj = [corners[usable[n].ids].astype(np.float32) for n in names]
        img = [usable[n].pixels.astype(np.float32).reshape(-1, 1, 2) for n in names]
        K0 = cv2.initCameraMatrix2D(obj, img, size)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        rms, K, dist, rvecs, tvecs, std_in, _, per_view = cv2.calibrateCameraExtended(
            obj, img, size, K0, None, flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS, criteria=criteria)
        per_view = per_view.ravel()
        limit = reject_factor * max(np.median(per_view), 1e-3)
        worst = int(np.argmax(per_view))
        if per_view[worst] <= limit or len(usable) <= MIN_VIEWS:
            break
        # Drop the worst view only, then recalibrate: one bad view inflates everyone's error.
        rejected[names[worst]] = f"reprojection RMS {per_view[worst]:.3f} px > {limit:.3f} px ({reject_factor}x median)"
        del usable[names[worst]]
    n_dist = DIST_MODELS[dist_model]
    std_in = std_in.ravel()
    sigma = {"fx": float(std_in[0]), "fy": float(std_in[1]), "cx": float(std_in[2]), "cy": float(std_in[3]),
             "dist": [float(v) for v in std_in[4:4 + n_dist]]}
    normals = np.array([exp_so3(r)[:, 2] for r in rvecs])
    spread = float(np.degrees(np.arccos(np.clip(normals @ normals.mean(0) / np.linalg.norm(normals.mean(0)),
                                                -1, 1))).max())
    rel = max(sigma["fx"] / K[0, 0], sigma["fy"] / K[1, 1])
    # Views that do not fix the focal length (boards all parallel to each other: Zhang's degenerate
    # case) fit equally well with other focal lengths, and OpenCV's σ, linearized at whichever one it
    # lands on, does not show it. So start again from a much shorter and a much longer focal length:
    # a well-posed problem comes back to the same one.
    others = []
    for factor in (0.5, 2.0):
        K1 = np.array([[K0[0, 0] * factor, 0, size[0] / 2], [0, K0[1, 1] * factor, size[1] / 2], [0, 0, 1]])
        rms1, K1, *_ = cv2.calibrateCamera(obj, img, size, K1, None, flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS,
                                           criteria=criteria)
        if rms1 <= 1.1 * rms:
            others.append(K1[0, 0])
    ambiguous = [f for f in others if abs(f / K[0, 0] - 1) > MAX_FOCAL_SIGMA]
    if ambiguous or spread < MIN_TILT_SPREAD_DEG:
        found = ", ".join(f"{f:.1f}" for f in [K[0, 0], *ambiguous])
        if spread < MIN_TILT_SPREAD_DEG:
            advice = f"tilt the board by at least {MIN_TILT_SPREAD_DEG:.0f}° in different directions"
        else:  # tilted enough: what is missing is perspective, a board small in the view or a narrow lens
            advice = ("the views show too little perspective: bring the board closer, so that it fills more of "
                      "the image, and tilt it more steeply")
        raise CalibrationError(
            f"degenerate views: over {len(usable)} views the focal length is not determined (fits equally well "
            f"at fx = {found} px; the board's orientation varies by {spread:.1f}°); {advice}")
    if not np.isfinite(rel) or rel > MAX_FOCAL_SIGMA:
        raise CalibrationError(
            f"too uncertain: over {len(usable)} views the focal length's relative σ is {100 * rel:.1f} % (limit "
            f"{100 * MAX_FOCAL_SIGMA:.0f} %); add views, with the board tilted in different directions and "
            f"reaching the image corners")
    return IntrinsicsResult(size[0], size[1], K, dist.ravel()[:n_dist], float(rms), sigma, names, rejected,
                            {n: float(e) for n, e in zip(names, per_view)},
                            {n: r.ravel() for n, r in zip(names, rvecs)}, {n: t.ravel() for n, t in zip(names, tvecs)})

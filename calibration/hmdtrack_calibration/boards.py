# SPDX-License-Identifier: Apache-2.0
"""Calibration targets: a chessboard or a ChArUco board, described by a spec string, and their corners
found in images with sub-pixel accuracy.

Spec strings (`--board`):
- `chessboard:COLSxROWS:SQUARE_M`: COLS × ROWS *inner* corners (OpenCV's pattern size), squares of
  SQUARE_M metres;
- `charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICTIONARY]`: COLS × ROWS *squares* (OpenCV's CharucoBoard),
  markers of MARKER_M metres, dictionary DICT_4X4_50 unless named.
Board frame (OpenCV's): origin at the first corner, x along a row, y down the columns, z into the board.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import CalibrationError

MIN_CORNERS = 6  # a pose from fewer (and nearly collinear) board corners is not worth keeping


@dataclass(frozen=True)
class Detection:
    """Corners found in one image: ids index the board's corner table."""

    ids: np.ndarray      # int [N]
    pixels: np.ndarray   # float64 [N, 2]

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Board:
    kind: str                  # chessboard | charuco
    cols: int
    rows: int
    square_m: float
    marker_m: float = 0.0
    dictionary: str = "DICT_4X4_50"

    @classmethod
    def parse(cls, spec: str) -> Board:
        parts = spec.split(":")
        kind = parts[0]
        try:
            if kind == "chessboard" and len(parts) == 3:
                cols, rows = _grid(parts[1])
                board = cls("chessboard", cols, rows, float(parts[2]))
            elif kind == "charuco" and len(parts) in (4, 5):
                cols, rows = _grid(parts[1])
                board = cls("charuco", cols, rows, float(parts[2]), float(parts[3]),
                            parts[4] if len(parts) == 5 else "DICT_4X4_50")
            else:
                raise ValueError("unknown layout")
        except ValueError as e:
            raise CalibrationError(
                f"--board {spec!r}: expected chessboard:COLSxROWS:SQUARE_M or "
                f"charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT] ({e})") from None
        board.validate(f"--board {spec!r}")
        return board

    @classmethod
    def from_metadata(cls, metadata: dict[str, str], where: str) -> Board:
        """The board a simulated calibration session names in its hmdtrack.yaml metadata."""
        try:
            if metadata.get("board.type") != "charuco":
                raise KeyError("board.type")
            cols, rows = _grid(metadata["board.squares"])
            board = cls("charuco", cols, rows, float(metadata["board.square_m"]), float(metadata["board.marker_m"]),
                        metadata["board.dictionary"])
        except (KeyError, ValueError) as e:
            raise CalibrationError(f"{where}: metadata does not describe a ChArUco board ({e}); give --board") from None
        board.validate(where)
        return board

    def validate(self, where: str) -> None:
        if not (2 <= self.cols <= 100 and 2 <= self.rows <= 100):
            raise CalibrationError(f"{where}: board size {self.cols}x{self.rows} must be within 2x2..100x100")
        if not 0 < self.square_m < 1:
            raise CalibrationError(f"{where}: square size {self.square_m} m must be within (0, 1)")
        if self.kind == "charuco":
            if not 0 < self.marker_m < self.square_m:
                raise CalibrationError(f"{where}: marker size {self.marker_m} m must be within (0, square size)")
            if not hasattr(cv2.aruco, self.dictionary):
                raise CalibrationError(f"{where}: unknown ArUco dictionary {self.dictionary!r}")

    def __str__(self) -> str:
        if self.kind == "chessboard":
            return f"chessboard:{self.cols}x{self.rows}:{self.square_m:g}"
        return f"charuco:{self.cols}x{self.rows}:{self.square_m:g}:{self.marker_m:g}:{self.dictionary}"

    @property
    def corners(self) -> np.ndarray:
        """Every corner's position on the board (board frame, metres) [N, 3], indexed by corner id."""
        if self.kind == "chessboard":
            j, i = np.mgrid[0:self.rows, 0:self.cols]
            return np.stack([i.ravel() * self.square_m, j.ravel() * self.square_m, np.zeros(i.size)], 1)
        return np.asarray(self._charuco().getChessboardCorners(), np.float64).reshape(-1, 3)

    def _charuco(self):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, d)

    def detect(self, gray: np.ndarray) -> Detection:
        """The board's corners in an 8-bit image, refined to sub-pixel; empty when it is not seen."""
        if gray.dtype != np.uint8:
            gray = cv2.normalize(gray, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        if self.kind == "chessboard":
            found, px = cv2.findChessboardCornersSB(gray, (self.cols, self.rows),
                                                    cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not found:
                return Detection(np.zeros(0, int), np.zeros((0, 2)))
            return Detection(np.arange(self.cols * self.rows), px.reshape(-1, 2).astype(np.float64))
        detector = cv2.aruco.CharucoDetector(self._charuco())
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) == 0:
            return Detection(np.zeros(0, int), np.zeros((0, 2)))
        px = corners.reshape(-1, 1, 2).astype(np.float32)
        # CharucoDetector's corners (OpenCV 4.10) come from the markers' homographies and sit about
        # half a pixel off the saddle points; cornerSubPix on the image brings them onto the corners.
        # The window stays inside half a square as the image shows it (the smallest spacing of
        # neighbouring detected corners), or it would pull corners onto their neighbours.
        spacing = _min_spacing(px.reshape(-1, 2))
        win = int(np.clip(spacing * 0.35, 2, 11))
        cv2.cornerSubPix(gray, px, (win, win), (-1, -1),
                         (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
        return Detection(ids.ravel().astype(int), px.reshape(-1, 2).astype(np.float64))


def _grid(text: str) -> tuple[int, int]:
    a, _, b = text.partition("x")
    return int(a), int(b)


def _min_spacing(px: np.ndarray) -> float:
    d = np.linalg.norm(px[:, None] - px[None], axis=2)
    d[d == 0] = np.inf
    return float(d.min()) if len(px) > 1 else 10.0

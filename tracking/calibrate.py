"""A printed chessboard as calibration target: lens model from several views, and the
bench-plane homography from one view of a board lying on the bench."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from .errors import TrackingError

_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 60, 1e-4)


@dataclass(frozen=True)
class CameraModel:
    """OpenCV pinhole model with distortion, and the calibration's RMS reprojection error [px]."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rms_px: float
    views: int

    def save(self, path: str | Path) -> Path:
        """Write the JSON that ``load_camera_model`` and ``--camera-model`` read."""
        path = Path(path)
        path.write_text(json.dumps({
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.ravel().tolist(),
            "rms_px": self.rms_px,
            "views": self.views,
        }, indent=2) + "\n", encoding="utf-8")
        return path


def _board_points(pattern: tuple[int, int], square_mm: float) -> np.ndarray:
    cols, rows = pattern
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_mm
    return np.hstack([grid, np.zeros((grid.shape[0], 1))]).astype(np.float32)


def find_board(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Inner corners (N, 2) [px] of a chessboard with ``pattern = (cols, rows)`` inner
    corners, sub-pixel refined, row by row; None when the board is not seen whole."""
    if len(pattern) != 2 or min(pattern) < 2:
        raise TrackingError(f"pattern={pattern} must be (cols, rows) inner corners, each >= 2")
    found, corners = cv2.findChessboardCorners(gray, tuple(int(v) for v in pattern),
                                               cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), _SUBPIX)
    return corners.reshape(-1, 2).astype(np.float64)


def calibrate_camera(images: Iterable[np.ndarray], pattern: tuple[int, int], square_mm: float) -> CameraModel:
    """Lens model from views of a flat chessboard in different poses (BGR or grey images).

    Radial k1, k2 and tangential p1, p2 are fitted (k3 fixed at 0, which a handful of
    views cannot pin down)."""
    if not square_mm > 0:
        raise TrackingError(f"square_mm={square_mm} must be > 0")
    object_pts, image_pts, size = [], [], None
    for image in images:
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        size = gray.shape[::-1]
        corners = find_board(gray, pattern)
        if corners is not None:
            object_pts.append(_board_points(pattern, square_mm))
            image_pts.append(corners.astype(np.float32).reshape(-1, 1, 2))
    if len(image_pts) < 3:
        raise TrackingError(f"the {pattern[0]}x{pattern[1]} chessboard was found in {len(image_pts)} views; need at least 3")
    rms, k, d, _, _ = cv2.calibrateCamera(object_pts, image_pts, size, None, None, flags=cv2.CALIB_FIX_K3)
    return CameraModel(k, d.ravel(), float(rms), len(image_pts))


def board_homography(gray: np.ndarray, pattern: tuple[int, int], square_mm: float,
                     undistort=None) -> tuple[np.ndarray, float]:
    """Homography image px -> bench mm from a chessboard lying on the bench (x along its
    columns, the coil axis) and the RMS misfit of its corners [mm].

    ``undistort`` maps corner pixels to undistorted pixels (lens model) when given."""
    corners = find_board(gray, pattern)
    if corners is None:
        raise TrackingError(f"no {pattern[0]}x{pattern[1]} chessboard found in the first frame")
    if undistort is not None:
        corners = undistort(corners)
    board = _board_points(pattern, square_mm)[:, :2].astype(np.float64)
    h, _ = cv2.findHomography(corners, board, 0)
    fitted = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), h).reshape(-1, 2)
    return h, float(np.sqrt(np.mean(np.sum((fitted - board) ** 2, axis=1))))

"""From image pixels to millimetres on the bench plane, along and across the coil axis."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from .errors import TrackingError


def load_camera_model(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Camera matrix (3x3) and distortion coefficients (OpenCV model) from a JSON file
    ``{"camera_matrix": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "dist_coeffs": [k1, k2, p1, p2, k3]}``,
    as ``cv2.calibrateCamera`` gives them."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        k = np.asarray(data["camera_matrix"], dtype=np.float64)
        d = np.asarray(data["dist_coeffs"], dtype=np.float64).ravel()
    except FileNotFoundError:
        raise TrackingError(f"camera model {str(path)!r} does not exist") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise TrackingError(f"camera model {str(path)!r} needs camera_matrix (3x3) and dist_coeffs (4, 5, 8, 12 or 14 numbers): {exc}") from None
    if k.shape != (3, 3) or d.size not in (4, 5, 8, 12, 14):
        raise TrackingError(f"camera model {str(path)!r}: camera_matrix shape {k.shape} must be (3, 3), dist_coeffs has {d.size} numbers (4, 5, 8, 12 or 14)")
    return k, d


class PlaneGeometry:
    """Image pixels -> bench mm: optional lens undistortion, then a plane homography.

    Bench x runs along the coil axis (forward positive), bench y across it.
    ``scale_rel_sigma`` is the relative standard uncertainty of the scale.
    """

    def __init__(self, homography: np.ndarray, scale_rel_sigma: float = 0.0, camera_matrix=None,
                 dist_coeffs=None, source: str = "markers"):
        self.homography = np.asarray(homography, dtype=np.float64)
        self.scale_rel_sigma = float(scale_rel_sigma)
        self.camera_matrix = None if camera_matrix is None else np.asarray(camera_matrix, dtype=np.float64)
        self.dist_coeffs = None if dist_coeffs is None else np.asarray(dist_coeffs, dtype=np.float64).ravel()
        if (self.camera_matrix is None) != (self.dist_coeffs is None):
            raise TrackingError("camera_matrix and dist_coeffs must be given together")
        if self.camera_matrix is not None and self.camera_matrix.shape != (3, 3):
            raise TrackingError(f"camera_matrix must be 3x3, got shape {self.camera_matrix.shape}")
        self.source = source

    @classmethod
    def similarity(cls, mm_per_px: float, axis_deg: float = 0.0, scale_rel_sigma: float = 0.0,
                   camera_matrix=None, dist_coeffs=None, source: str = "given") -> "PlaneGeometry":
        """Uniform scale [mm/px] with the coil axis at ``axis_deg`` (counter-clockwise from image +x)."""
        if not mm_per_px > 0:
            raise TrackingError(f"mm_per_px={mm_per_px} must be > 0")
        a = np.deg2rad(axis_deg)
        along = np.array([np.cos(a), -np.sin(a)])
        normal = np.array([np.sin(a), np.cos(a)])
        h = np.eye(3)
        h[0, :2], h[1, :2] = along * mm_per_px, normal * mm_per_px
        return cls(h, scale_rel_sigma, camera_matrix, dist_coeffs, source)

    def undistort(self, points_px: np.ndarray) -> np.ndarray:
        """Pixel positions with the lens distortion removed, shape (N, 2)."""
        pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        if self.camera_matrix is None:
            return pts
        return cv2.undistortPoints(pts.reshape(-1, 1, 2), self.camera_matrix, self.dist_coeffs,
                                   P=self.camera_matrix).reshape(-1, 2)

    def to_mm(self, points_px: np.ndarray) -> np.ndarray:
        """Bench positions (along, across the axis) [mm] of image positions [px], shape (N, 2)."""
        pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        out = np.full(pts.shape, np.nan)
        good = np.all(np.isfinite(pts), axis=1)
        if np.any(good):
            und = self.undistort(pts[good])
            out[good] = cv2.perspectiveTransform(und.reshape(-1, 1, 2), self.homography).reshape(-1, 2)
        return out

    def mm_per_px_at(self, point_px: np.ndarray, step_px: float = 0.5) -> float:
        """Local scale around an image point [mm/px] (square root of the Jacobian's determinant)."""
        p = np.asarray(point_px, dtype=np.float64).reshape(2)
        q = self.to_mm(np.array([p - [step_px, 0], p + [step_px, 0], p - [0, step_px], p + [0, step_px]]))
        jac = np.stack([(q[1] - q[0]), (q[3] - q[2])], axis=1) / (2 * step_px)
        return float(np.sqrt(abs(np.linalg.det(jac))))

    def axis_sigma_mm(self, point_px: np.ndarray, sigma_px: np.ndarray) -> np.ndarray:
        """Standard uncertainty along the axis [mm] of positions with pixel sigmas (N, 2)."""
        pts = np.asarray(point_px, dtype=np.float64).reshape(-1, 2)
        sig = np.asarray(sigma_px, dtype=np.float64).reshape(-1, 2)
        out = np.full(len(pts), np.nan)
        good = np.all(np.isfinite(pts), axis=1) & np.all(np.isfinite(sig), axis=1)
        if np.any(good):
            p = pts[good]
            dx = self.to_mm(p + [0.5, 0]) - self.to_mm(p - [0.5, 0])
            dy = self.to_mm(p + [0, 0.5]) - self.to_mm(p - [0, 0.5])
            out[good] = np.hypot(dx[:, 0] * sig[good, 0], dy[:, 0] * sig[good, 1])
        return out

"""Camera optics of the synthetic camera: tilt (a homography of the bench plane) and
radial lens distortion in the OpenCV model, as one precomputed remap."""

from __future__ import annotations

import cv2
import numpy as np

from .config import CameraConfig


class Optics:
    """Maps between plane pixels (an ideal top view at ``px_per_mm``) and image pixels.

    The scene is drawn as the bench plane seen from straight above; the camera then
    pitches by ``tilt_deg`` while still aiming at the frame centre (homography
    ``K R K^-1`` recentred) and the
    lens bends the picture radially with ``k1, k2``. Pixel centres are at integer
    coordinates, as in OpenCV.
    """

    def __init__(self, config: CameraConfig):
        w, h = config.width, config.height
        f = config.focal
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
        self.camera_matrix = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
        self.dist_coeffs = np.array([config.distortion[0], config.distortion[1], 0.0, 0.0, 0.0])
        t = np.deg2rad(config.tilt_deg)
        rotation = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(t), -np.sin(t)], [0.0, np.sin(t), np.cos(t)]])
        k = self.camera_matrix
        turned = k @ rotation @ np.linalg.inv(k)
        seen = np.linalg.solve(turned, [cx, cy, 1.0])
        recentre = np.array([[1.0, 0.0, seen[0] / seen[2] - cx], [0.0, 1.0, seen[1] / seen[2] - cy], [0.0, 0.0, 1.0]])
        self.homography = turned @ recentre
        self.identity = config.tilt_deg == 0.0 and not np.any(self.dist_coeffs)
        self._maps = None if self.identity else self._build_maps(w, h)

    def _build_maps(self, w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pixels = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
        if np.any(self.dist_coeffs):
            pixels = cv2.undistortPoints(pixels, self.camera_matrix, self.dist_coeffs, P=self.camera_matrix)
        plane = cv2.perspectiveTransform(pixels, np.linalg.inv(self.homography)).reshape(h, w, 2)
        return cv2.convertMaps(
            plane[..., 0].astype(np.float32), plane[..., 1].astype(np.float32), cv2.CV_16SC2
        )

    def image_from_plane(self, plane_image: np.ndarray) -> np.ndarray:
        """Warp a rendered top view into what the tilted, distorting camera records."""
        if self.identity:
            return plane_image
        return cv2.remap(plane_image, self._maps[0], self._maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def project(self, plane_px: np.ndarray) -> np.ndarray:
        """Image pixel positions of plane pixel positions, shape (..., 2)."""
        pts = np.asarray(plane_px, dtype=np.float64)
        if self.identity:
            return pts.copy()
        flat = cv2.perspectiveTransform(pts.reshape(-1, 1, 2), self.homography).reshape(-1, 2)
        if np.any(self.dist_coeffs):
            k = self.camera_matrix
            xn = (flat - k[[0, 1], [2, 2]]) / k[0, 0]
            r2 = np.sum(xn**2, axis=1, keepdims=True)
            k1, k2 = self.dist_coeffs[:2]
            flat = xn * (1.0 + k1 * r2 + k2 * r2**2) * k[0, 0] + k[[0, 1], [2, 2]]
        return flat.reshape(pts.shape)

"""Finding the capsule in the first frame: a pale, unsaturated, elongated blob."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import TrackingError

_MIN_ASPECT = 1.4
_MAX_ASPECT = 5.0


@dataclass(frozen=True)
class CapsuleOutline:
    """The capsule's outline in the image: centre [px], length and width [px], angle [deg]."""

    center: tuple[float, float]
    length_px: float
    width_px: float
    angle_deg: float

    def box(self, margin_px: float = 3.0) -> tuple[int, int, int, int]:
        """Axis-aligned box (x, y, w, h) around the outline [px]."""
        pts = cv2.boxPoints((self.center, (self.length_px, self.width_px), self.angle_deg))
        x0, y0 = np.floor(pts.min(axis=0) - margin_px).astype(int)
        x1, y1 = np.ceil(pts.max(axis=0) + margin_px).astype(int)
        return int(x0), int(y0), int(x1 - x0 + 1), int(y1 - y0 + 1)

    def inside_weights(self, box: tuple[int, int, int, int], erode_px: float = 1.0) -> np.ndarray:
        """1 for pixels of ``box`` lying at least ``erode_px`` inside the stadium outline, else 0."""
        x0, y0, w, h = box
        ys, xs = np.mgrid[y0:y0 + h, x0:x0 + w].astype(np.float64)
        a = np.deg2rad(self.angle_deg)
        rx, ry = xs - self.center[0], ys - self.center[1]
        u = rx * np.cos(a) + ry * np.sin(a)
        v = -rx * np.sin(a) + ry * np.cos(a)
        r = self.width_px / 2.0
        straight = max(self.length_px / 2.0 - r, 0.0)
        d = np.hypot(np.maximum(np.abs(u) - straight, 0.0), v) - r
        return (d < -erode_px).astype(np.float32)


def _block(mask: np.ndarray, exclude: list[np.ndarray]) -> None:
    """Clear ``mask`` over each quadrilateral grown to twice its size, in place."""
    for quad in exclude:
        c = quad.mean(axis=0)
        grown = (quad - c) * 2.0 + c
        cv2.fillConvexPoly(mask, np.round(grown).astype(np.int32), 0)


def _close(mask: np.ndarray, size: int) -> np.ndarray:
    """Morphological closing with an elliptic kernel ``size`` px across (odd), computed
    only over the mask's content grown by ``size``: further out the closing is empty,
    and inside that box it equals the closing of the whole mask."""
    x, y, w, h = cv2.boundingRect(mask)
    out = np.zeros_like(mask)
    if w == 0:
        return out
    x0, y0 = max(x - size, 0), max(y - size, 0)
    x1, y1 = min(x + w + size, mask.shape[1]), min(y + h + size, mask.shape[0])
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    out[y0:y1, x0:x1] = cv2.morphologyEx(mask[y0:y1, x0:x1], cv2.MORPH_CLOSE, kernel)
    return out


def find_capsule(frame: np.ndarray, exclude: list[np.ndarray] | None = None,
                 roi: tuple[int, int, int, int] | None = None) -> CapsuleOutline:
    """The capsule in a BGR frame: the largest pale, low-saturation, elongated blob.

    ``exclude`` lists quadrilaterals (marker corners, (4, 2) px) whose surroundings are
    ignored (white marker cards look like the capsule); ``roi`` limits the search.
    """
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    pale = cv2.inRange(hsv, (0, 0, 91), (255, 69, 255))
    if exclude:
        _block(pale, exclude)
    if roi is not None:
        x, y, w, h = roi
        keep = np.zeros_like(pale)
        keep[max(y, 0):y + h, max(x, 0):x + w] = 255
        pale &= keep
    k = max(3, int(round(min(frame.shape[:2]) / 200)) | 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    pale = cv2.morphologyEx(pale, cv2.MORPH_OPEN, kernel)
    pale = _close(pale, 4 * k + 1)
    contours, _ = cv2.findContours(pale, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    best = None
    for contour in contours:
        area = cv2.contourArea(contour)
        if area < 100:
            continue
        (cx, cy), (w, h), angle = cv2.minAreaRect(contour)
        length, width = max(w, h), min(w, h)
        if width <= 0 or not _MIN_ASPECT <= length / width <= _MAX_ASPECT:
            continue
        if best is None or area > best[0]:
            if h > w:
                angle += 90.0
            best = (area, CapsuleOutline((float(cx), float(cy)), float(length), float(width), float(angle)))
    if best is None:
        raise TrackingError("no capsule found in the first frame (no pale elongated blob); give its box with roi=(x, y, w, h)")
    return best[1]

"""Sub-pixel registration of the capsule template in each frame.

Method: inverse-compositional Lucas–Kanade for a translation, with a lighting model
(gain varying linearly over the template, plus offset) fitted at every iteration so
flicker and the capsule moving through uneven light do not pull the position. It
runs on the template pixels with the strongest gradients inside the capsule outline
(edge pixels mix in the background, which does not move with the capsule), image
values by bicubic interpolation. The sharp level starts from the predicted position;
a Gaussian-blurred level widens the capture range when that fails. A normalised
cross-correlation search (``cv2.matchTemplate`` with a parabolic peak fit)
re-acquires the capsule when the prediction is off or after it was lost; over a wide
area it first finds the peak on images shrunk ``_SEARCH_SHRINK`` times, then the
full-resolution correlation around it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

_COARSE_SIGMA_PX = 2.0
_STOP_PX = 2e-3
_QUICK_ITER = 5
_QUICK_REACH_PX = 1.0
_SEARCH_SHRINK = 4
"""the wide search's coarse level: image and template shrunk this many times (area average)"""
_SEARCH_MARGIN = 2 * _SEARCH_SHRINK
"""full-resolution positions searched either side of the coarse peak [px]"""
_COARSE_MIN_PX = 8
"""smallest side of the shrunk template [px]; a smaller template is searched at full resolution only"""
_BLUR_REACH_PX = 32
"""how far the blurred level may move from its start on an image blurred only around it [px]"""


@dataclass(frozen=True)
class Fix:
    """Where the template's reference point is in one frame [px], and how sure we are."""

    x: float
    y: float
    sigma_x: float
    sigma_y: float
    confidence: float
    converged: bool


class _Level:
    """Template pixels, gradients and the Gauss–Newton matrix at one blur level."""

    def __init__(self, template: np.ndarray, weights: np.ndarray, ref: np.ndarray, n_points: int, sigma: float):
        t = cv2.GaussianBlur(template, (0, 0), sigma) if sigma > 0 else template
        gx = cv2.Sobel(t, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8)
        gy = cv2.Sobel(t, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)
        strength = (gx * gx + gy * gy) * weights
        strength[[0, -1], :] = 0
        strength[:, [0, -1]] = 0
        flat = strength.ravel()
        k = min(n_points, int(np.count_nonzero(flat)))
        if k < 16:
            raise ValueError("the capsule template has too little contrast to track")
        idx = np.argpartition(flat, -k)[-k:]
        ys, xs = np.unravel_index(idx, t.shape)
        self.dx = (xs - ref[0]).astype(np.float32)
        self.dy = (ys - ref[1]).astype(np.float32)
        self.values = t[ys, xs].astype(np.float64)
        self.values_c = self.values - self.values.mean()
        self.norm = float(np.sqrt(np.sum(self.values_c**2)))
        span = max(float(np.ptp(self.dx)), float(np.ptp(self.dy)), 1.0)
        u, v = self.dx / span, self.dy / span
        self.photometric = np.stack([self.values, self.values * u, self.values * v, np.ones_like(self.values)], axis=1)
        self.photometric_pinv = np.linalg.pinv(self.photometric)
        self.gain_basis = np.stack([np.ones_like(u), u, v], axis=1).astype(np.float64)
        self.jac = np.stack([gx[ys, xs], gy[ys, xs]], axis=1).astype(np.float64)
        self.hessian_inv = np.linalg.inv(self.jac.T @ self.jac)
        self.descent = self.hessian_inv @ self.jac.T
        self.map_x, self.map_y = self.dx.reshape(1, -1), self.dy.reshape(1, -1)
        self.sigma = sigma

    def sample(self, image: np.ndarray, x: float, y: float) -> np.ndarray:
        mx = self.map_x + np.float32(x)
        my = self.map_y + np.float32(y)
        return cv2.remap(image, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE).ravel().astype(np.float64)

    def residual(self, sampled: np.ndarray) -> np.ndarray | None:
        """Sampled values brought to the template's lighting minus the template.

        Lighting model: sampled = (a + b u + c v) * template + d, with (u, v) the
        position in the template, so a brightness gradient over the capsule that
        changes as it moves does not pull the position.
        """
        coeffs = self.photometric_pinv @ sampled
        gain = self.gain_basis @ coeffs[:3]
        if gain.min() <= 1e-3:
            return None
        out = sampled - coeffs[3]
        out /= gain
        out -= self.values
        return out

    def iterate(self, image: np.ndarray, x: float, y: float,
                max_iter: int) -> tuple[float, float, np.ndarray, np.ndarray | None, bool]:
        """Gauss–Newton steps from (x, y) until a step is below ``_STOP_PX``.

        Returns the position, the values sampled at the last evaluated position (at
        most ``_STOP_PX`` from the returned one, close enough for confidence and
        residual), their residual when it was computed (else None), and whether it
        converged."""
        step = np.zeros(2)
        sampled = self.sample(image, x, y)
        for _ in range(max_iter):
            residual = self.residual(sampled)
            if residual is None:
                return x, y, sampled, None, False
            step = self.descent @ residual
            x, y = x - step[0], y - step[1]
            if abs(step[0]) < _STOP_PX and abs(step[1]) < _STOP_PX:
                return x, y, sampled, residual, True
            sampled = self.sample(image, x, y)
        return x, y, sampled, None, bool(np.hypot(*step) < 0.05)


class TemplateTracker:
    """Tracks one template (a grey patch and a weight mask) through grey frames.

    ``ref`` is the reference point inside the patch whose frame position is reported.
    """

    def __init__(self, template: np.ndarray, weights: np.ndarray, ref: tuple[float, float], n_points: int = 1500):
        self.template = template.astype(np.float32)
        ref_arr = np.asarray(ref, dtype=np.float64)
        self.ref = ref_arr
        self.levels = [
            _Level(self.template, weights, ref_arr, n_points // 2, _COARSE_SIGMA_PX),
            _Level(self.template, weights, ref_arr, n_points, 0.0),
        ]
        self.box_size = template.shape[::-1]
        th, tw = self.template.shape
        shrunk = (tw // _SEARCH_SHRINK, th // _SEARCH_SHRINK)
        self._coarse = (cv2.resize(self.template, shrunk, interpolation=cv2.INTER_AREA)
                        if min(shrunk) >= _COARSE_MIN_PX else None)

    def locate(self, image: np.ndarray, x: float, y: float, max_iter: int = 12) -> Fix:
        """Refine a position guess ``(x, y)`` [px in ``image``] to sub-pixel precision.

        The sharp level alone first: from a good prediction it converges in a few
        steps. When it does not, or wanders off, the blurred level brings the guess
        into its capture range and the sharp level finishes.
        """
        coarse, fine = self.levels
        fx, fy, sampled, residual, ok = fine.iterate(image, x, y, _QUICK_ITER)
        if not ok or np.hypot(fx - x, fy - y) > _QUICK_REACH_PX:
            blurred, ox, oy = self._blurred_around(image, x, y, coarse.sigma)
            cx, cy, _, _, ok = coarse.iterate(blurred, x - ox, y - oy, max_iter)
            cx, cy = cx + ox, cy + oy
            if not ok:
                return Fix(cx, cy, np.inf, np.inf, 0.0, False)
            fx, fy, sampled, residual, ok = fine.iterate(image, cx, cy, max_iter)
        return self._fix(fine, fx, fy, sampled, residual, ok)

    def _blurred_around(self, image: np.ndarray, x: float, y: float, sigma: float) -> tuple[np.ndarray, int, int]:
        """The part of ``image`` the template covers at (x, y) [px], widened by
        ``_BLUR_REACH_PX`` and the kernel's radius, blurred (as blurring all of ``image``
        gives it there), and its top-left corner."""
        th, tw = self.template.shape
        pad = _BLUR_REACH_PX + int(np.ceil(4 * sigma)) + 1
        left, top = int(np.floor(x - self.ref[0])), int(np.floor(y - self.ref[1]))
        x0, y0 = max(left - pad, 0), max(top - pad, 0)
        x1, y1 = min(left + tw + pad, image.shape[1]), min(top + th + pad, image.shape[0])
        if x1 - x0 < 2 or y1 - y0 < 2:
            return cv2.GaussianBlur(image, (0, 0), sigma), 0, 0
        return cv2.GaussianBlur(image[y0:y1, x0:x1], (0, 0), sigma), x0, y0

    @staticmethod
    def _fix(fine: "_Level", x: float, y: float, sampled: np.ndarray, residual: np.ndarray | None, ok: bool) -> Fix:
        sc = sampled - sampled.mean()
        norm = float(np.sqrt(sc @ sc))
        confidence = float(sc @ fine.values_c) / (norm * fine.norm) if norm > 0 else 0.0
        if residual is None:
            residual = fine.residual(sampled)
        if residual is not None:
            dof = max(len(residual) - 6, 1)
            cov = fine.hessian_inv * float(residual @ residual) / dof
            sx, sy = float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))
        else:
            sx = sy = np.inf
        return Fix(float(x), float(y), sx, sy, max(confidence, 0.0), ok)

    def search(self, image: np.ndarray) -> tuple[float, float, float]:
        """Best match of the whole template anywhere in ``image``: (x, y, score) of the
        reference point [px in ``image``], peak refined by a parabola, score NCC.

        Where the template fits at many more positions than the full-resolution margin
        around a coarse peak holds, the peak is found on the shrunk level first."""
        th, tw = self.template.shape
        if image.shape[0] < th or image.shape[1] < tw:
            return np.nan, np.nan, 0.0
        span_y, span_x = image.shape[0] - th, image.shape[1] - tw
        if self._coarse is None or min(span_x, span_y) <= 4 * _SEARCH_MARGIN:
            return self._match(image)
        f = _SEARCH_SHRINK
        height, width = image.shape[0] // f, image.shape[1] // f      # whole cells: OpenCV's fast integer-scale path
        small = cv2.resize(image[: height * f, : width * f], (width, height), interpolation=cv2.INTER_AREA)
        coarse = cv2.matchTemplate(small.astype(np.float32), self._coarse, cv2.TM_CCOEFF_NORMED)
        _, _, _, (cx, cy) = cv2.minMaxLoc(coarse)
        x0, y0 = max(cx * f - _SEARCH_MARGIN, 0), max(cy * f - _SEARCH_MARGIN, 0)
        x1, y1 = min(cx * f + _SEARCH_MARGIN, span_x), min(cy * f + _SEARCH_MARGIN, span_y)
        x, y, score = self._match(image[y0:y1 + th, x0:x1 + tw])
        return x + x0, y + y0, score

    def _match(self, image: np.ndarray) -> tuple[float, float, float]:
        """The full-resolution search of :meth:`search` over all of ``image``."""
        scores = cv2.matchTemplate(image.astype(np.float32), self.template, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(scores)
        ox = _parabola(scores[by, bx - 1:bx + 2]) if 0 < bx < scores.shape[1] - 1 else 0.0
        oy = _parabola(scores[by - 1:by + 2, bx]) if 0 < by < scores.shape[0] - 1 else 0.0
        return bx + ox + self.ref[0], by + oy + self.ref[1], float(best)


def _parabola(v: np.ndarray) -> float:
    """Vertex offset of the parabola through three equally spaced samples."""
    den = v[0] - 2 * v[1] + v[2]
    return float(0.5 * (v[0] - v[2]) / den) if den < 0 else 0.0

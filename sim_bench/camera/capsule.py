"""Drawing of the capsule (a stadium in top view: cylinder with hemispherical ends) with
its shading, its soft shadow and blur over the exposure.

The look is computed once in closed form with pixel-area coverage (anti-aliased) and
then moved to each sub-pixel position per frame."""

from __future__ import annotations

import cv2
import numpy as np

from .config import CameraConfig
from .scene import _BAND_BGR, _DOME_BGR, _SHELL_BGR, axis_vectors

_LIGHT = np.array([-0.35, -0.45, 0.82])
_SHADOW_OFFSET_MM = np.array([0.9, 1.3])
_SHADOW_SOFTNESS_MM = 1.6
_SHADOW_DEPTH = 0.45


def _box(lo: np.ndarray | float, hi: np.ndarray | float, x: np.ndarray, px_mm: float) -> np.ndarray:
    """Pixel coverage of the interval [lo, hi] (mm) at positions x (mm), box-filtered."""
    return np.clip((x - lo) / px_mm + 0.5, 0.0, 1.0) * np.clip((hi - x) / px_mm + 0.5, 0.0, 1.0)


def _blur_kernel(offsets_px: np.ndarray) -> np.ndarray:
    """Correlation kernel averaging copies shifted by ``offsets_px`` (N, 2), bilinear splats."""
    reach = int(np.ceil(np.abs(offsets_px).max())) + 1
    kernel = np.zeros((2 * reach + 1, 2 * reach + 1), np.float32)
    for dx, dy in -offsets_px:
        x0, y0 = int(np.floor(dx)), int(np.floor(dy))
        fx, fy = dx - x0, dy - y0
        for ix, wx in ((x0, 1 - fx), (x0 + 1, fx)):
            for iy, wy in ((y0, 1 - fy), (y0 + 1, fy)):
                kernel[reach + iy, reach + ix] += wx * wy
    return kernel / kernel.sum()


class CapsuleSprite:
    """Draws the capsule into a window of the plane image at sub-pixel positions."""


    def __init__(self, config: CameraConfig):
        self.config = config
        self.along, self.normal = axis_vectors(config)
        self.radius = config.capsule_diameter_mm / 2.0
        self.half_straight = max(config.capsule_length_mm / 2.0 - self.radius, 0.0)
        a = np.deg2rad(config.axis_deg)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        light_xy = rot.T @ _LIGHT[:2]
        self.light = np.array([light_xy[0], light_xy[1], _LIGHT[2]]) / np.linalg.norm(_LIGHT)
        pad = np.linalg.norm(_SHADOW_OFFSET_MM) + 2 * _SHADOW_SOFTNESS_MM
        half_l, half_d = config.capsule_length_mm / 2.0 + pad, config.capsule_diameter_mm / 2.0 + pad
        c, s = abs(np.cos(a)), abs(np.sin(a))
        self.reach_px = np.array([half_l * c + half_d * s, half_l * s + half_d * c]) * config.px_per_mm + 4
        self._build_sprites()

    def _local(self, xs, ys, center_px):
        ppm = self.config.px_per_mm
        rx, ry = xs - center_px[0], ys - center_px[1]
        u = (rx * self.along[0] + ry * self.along[1]) / ppm
        v = (rx * self.normal[0] + ry * self.normal[1]) / ppm
        return u, v

    def _sdf(self, u, v):
        du = np.maximum(np.abs(u) - self.half_straight, 0.0)
        q = np.sqrt(du * du + v * v)
        return q - self.radius, du, q

    def _appearance(self, u, v):
        """Coverage alpha and shaded colour (BGR, 0..1) at local positions (mm)."""
        px_mm = 1.0 / self.config.px_per_mm
        d, du, q = self._sdf(u, v)
        alpha = np.clip(0.5 - d / px_mm, 0.0, 1.0)
        r = self.radius
        z = np.sqrt(np.clip(1.0 - (q / r) ** 2, 0.0, 1.0))
        nu = np.sign(u) * du / r
        nv = v / r
        lambert = np.clip(nu * self.light[0] + nv * self.light[1] + z * self.light[2], 0.0, 1.0)
        spec = 0.25 * np.exp(-(((v + 0.35 * r) / (0.14 * r)) ** 2)) * (du < 0.5 * r)
        band = _box(-4.0, -1.5, u, px_mm)[..., None]
        dome = np.clip((u - self.half_straight - 0.6) / px_mm + 0.5, 0.0, 1.0)[..., None]
        dot = np.clip(0.5 - (np.hypot(u - 4.0, v - 1.5) - 0.9) / px_mm, 0.0, 1.0)[..., None]
        base = _SHELL_BGR * (1 - band) + _BAND_BGR * band
        base = base * (1 - dome) + _DOME_BGR * dome
        base = base * (1 - dot) + _BAND_BGR * dot
        colour = base * (0.35 + 0.65 * lambert)[..., None] + spec[..., None]
        return alpha, colour

    def _shadow(self, u, v):
        d, _, _ = self._sdf(u - _SHADOW_OFFSET_MM[0], v - _SHADOW_OFFSET_MM[1])
        return 1.0 - _SHADOW_DEPTH * np.clip(0.5 - d / _SHADOW_SOFTNESS_MM, 0.0, 1.0)

    def _build_sprites(self) -> None:
        """Pre-multiplied colour + coverage (4 channels) and shadow, centred in the arrays."""
        hx, hy = np.ceil(self.reach_px).astype(int)
        self.sprite_center = np.array([hx, hy], dtype=np.float64)
        ys, xs = np.mgrid[0:2 * hy + 1, 0:2 * hx + 1].astype(np.float64)
        u, v = self._local(xs, ys, self.sprite_center)
        alpha, colour = self._appearance(u, v)
        self.sprite = np.dstack([colour * alpha[..., None], alpha]).astype(np.float32)
        self.shadow = self._shadow(u, v).astype(np.float32)

    def window(self, centers_px: np.ndarray, shape: tuple[int, int]) -> tuple[slice, slice] | None:
        """Pixel window of the plane image touched by the capsule at these centres."""
        lo = np.floor(centers_px.min(axis=0) - self.reach_px).astype(int)
        hi = np.ceil(centers_px.max(axis=0) + self.reach_px).astype(int) + 1
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, [shape[1], shape[0]])
        if np.any(hi <= lo):
            return None
        return slice(lo[1], hi[1]), slice(lo[0], hi[0])

    def draw(self, window, background: np.ndarray, illumination: np.ndarray, centers_px: np.ndarray) -> np.ndarray:
        """The plane-image ``window`` of ``background`` (float BGR, lit) with the capsule
        averaged over the exposure samples ``centers_px`` (N, 2); ``illumination`` of the
        same window lights the capsule.

        The area-filtered sprite is moved to each sub-pixel position by Lanczos
        interpolation, which shifts a band-limited picture without bias.
        """
        y_sl, x_sl = window
        size = (x_sl.stop - x_sl.start, y_sl.stop - y_sl.start)
        mean = centers_px.mean(axis=0)
        shift = mean - self.sprite_center - [x_sl.start, y_sl.start]
        m = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
        sprite = cv2.warpAffine(self.sprite, m, size, flags=cv2.INTER_LANCZOS4, borderMode=cv2.BORDER_CONSTANT)
        shade = cv2.warpAffine(self.shadow, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
        if len(centers_px) > 1:
            kernel = _blur_kernel(centers_px - mean)
            sprite = cv2.filter2D(sprite, -1, kernel, borderType=cv2.BORDER_CONSTANT)
            shade = cv2.filter2D(shade, -1, kernel, borderType=cv2.BORDER_REPLICATE)
        cover = np.clip(sprite[..., 3:], 0.0, 1.0)
        return sprite[..., :3] * illumination[..., None] + (1.0 - cover) * background * shade[..., None]

    def render_into(self, plane: np.ndarray, lit: np.ndarray, illumination: np.ndarray, centers_px: np.ndarray) -> None:
        """Draw the capsule into the uint8 plane image ``plane`` (lit background ``lit``)."""
        window = self.window(centers_px, plane.shape[:2])
        if window is None:
            return
        patch = self.draw(window, lit[window], illumination[window], centers_px)
        plane[window] = np.round(np.clip(patch, 0.0, 1.0) * 255.0).astype(np.uint8)

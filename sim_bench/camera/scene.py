"""The bench as the camera sees it from above: intestine on a dark half-tube, printed
ArUco markers on white cards, the sync LED and the capsule, drawn in plane pixels.

Everything static is drawn once (``StaticScene``); the capsule is drawn per frame into a
small window by ``draw_capsule`` from closed-form shading, anti-aliased by pixel coverage
so its position is exact to a small fraction of a pixel.
"""

from __future__ import annotations

import cv2
import numpy as np

from .config import CameraConfig

_INTESTINE_BGR = np.array([0.52, 0.50, 0.86], np.float32)
_TUBE_BGR = np.array([0.07, 0.07, 0.08], np.float32)
_TABLE_BGR = np.array([0.16, 0.15, 0.15], np.float32)
_CARD_BGR = np.array([0.93, 0.93, 0.92], np.float32)
_INK_BGR = np.array([0.05, 0.05, 0.05], np.float32)
_SHELL_BGR = np.array([0.88, 0.90, 0.91], np.float32)
_BAND_BGR = np.array([0.30, 0.32, 0.36], np.float32)
_DOME_BGR = np.array([0.80, 0.74, 0.62], np.float32)
_LED_OFF_BGR = np.array([0.10, 0.10, 0.22], np.float32)
_LED_ON_BGR = np.array([0.75, 0.90, 1.00], np.float32)
_SUPERSAMPLE = 8


def axis_vectors(config: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors of the coil axis and its left normal in plane pixels (y down)."""
    a = np.deg2rad(config.axis_deg)
    along = np.array([np.cos(a), -np.sin(a)])
    normal = np.array([np.sin(a), np.cos(a)])
    return along, normal


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined OpenCV ArUco dictionary called ``name`` (e.g. ``DICT_4X4_50``)."""
    code = getattr(cv2.aruco, name, None)
    if not name.startswith("DICT_") or not isinstance(code, int):
        raise ValueError(f"marker_dictionary={name!r} is not an OpenCV ArUco dictionary (e.g. DICT_4X4_50)")
    return cv2.aruco.getPredefinedDictionary(code)


class StaticScene:
    """The lit top view without the capsule, plus where the markers and the LED are."""

    def __init__(self, config: CameraConfig):
        self.config = config
        self.along, self.normal = axis_vectors(config)
        self.origin = np.array(config.origin, dtype=np.float64)
        h, w = config.height, config.width
        ppm = config.px_per_mm
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
        rel_x, rel_y = xs - self.origin[0], ys - self.origin[1]
        self.s_mm = ((rel_x * self.along[0] + rel_y * self.along[1]) / ppm).astype(np.float32)
        self.n_mm = ((rel_x * self.normal[0] + rel_y * self.normal[1]) / ppm).astype(np.float32)
        rng = np.random.default_rng(config.seed)
        self.illumination = self._illumination(xs, ys)
        albedo = self._albedo(rng)
        self.marker_corners = {}
        self._draw_markers(albedo)
        led_reach = np.ceil(config.led_radius_mm * ppm * 2.0) + 2
        self.led_center = self.origin + self.normal * -(h / 2.0 - led_reach - 2.0)
        self.lit = np.clip(albedo * self.illumination[..., None], 0.0, 1.0).astype(np.float32)
        self.lit_u8 = np.round(self.lit * 255.0).astype(np.uint8)
        self._led_window, self._led_mask = self._led_geometry()

    def _illumination(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        w, h = self.config.width, self.config.height
        lx, ly = 0.35 * w, 0.30 * h
        spot = np.exp(-((xs - lx) ** 2 + (ys - ly) ** 2) / (2.0 * (0.45 * w) ** 2))
        r2 = ((xs - w / 2.0) ** 2 + (ys - h / 2.0) ** 2) / (0.5 * np.hypot(w, h)) ** 2
        return ((0.55 + 0.55 * spot) * (1.0 - 0.25 * r2)).astype(np.float32)

    def _blurred_noise(self, rng: np.random.Generator, sigma_mm: float) -> np.ndarray:
        h, w = self.config.height, self.config.width
        field = rng.standard_normal((h, w)).astype(np.float32)
        field = cv2.GaussianBlur(field, (0, 0), max(0.5, sigma_mm * self.config.px_per_mm))
        return field / (field.std() + 1e-12)

    def _albedo(self, rng: np.random.Generator) -> np.ndarray:
        cfg = self.config
        h_mm = cfg.height / cfg.px_per_mm
        inner, outer = 0.28 * h_mm, 0.36 * h_mm
        n_abs = np.abs(self.n_mm)
        warp = 1.2 * self._blurred_noise(rng, 6.0)
        folds = np.cos(2.0 * np.pi * (self.s_mm + warp) / 4.5 + 0.6 * self._blurred_noise(rng, 3.0))
        crease = np.clip(folds - 0.75, 0.0, None) * 1.6
        mottling = 0.10 * self._blurred_noise(rng, 2.5) + 0.05 * self._blurred_noise(rng, 0.4)
        shade = 1.0 + 0.08 * folds - 0.35 * crease + mottling
        curvature = np.sqrt(np.clip(1.0 - (n_abs / outer) ** 2, 0.0, 1.0))
        intestine = _INTESTINE_BGR[None, None, :] * (shade * (0.7 + 0.3 * curvature))[..., None]
        vessels = np.zeros(self.s_mm.shape, np.float32)
        for _ in range(6):
            start = rng.uniform([0, 0], [cfg.width, cfg.height])
            steps = np.cumsum(rng.normal(0, 1, (60, 2)) * 0.8 * cfg.px_per_mm + rng.normal(0, 1, 2) * cfg.px_per_mm, axis=0)
            pts = np.round(start + steps).astype(np.int32)
            cv2.polylines(vessels, [pts], False, 1.0, max(1, int(0.25 * cfg.px_per_mm)), cv2.LINE_AA)
        vessels = cv2.GaussianBlur(vessels, (0, 0), 0.3 * cfg.px_per_mm)
        intestine *= (1.0 - 0.35 * vessels[..., None] * np.array([0.6, 0.8, 0.1], np.float32))
        wall_shade = (0.7 + 0.6 * (n_abs - inner) / (outer - inner))[..., None]
        tube = _TUBE_BGR[None, None, :] * wall_shade + 0.02 * self._blurred_noise(rng, 0.5)[..., None]
        table = _TABLE_BGR[None, None, :] * (1.0 + 0.08 * self._blurred_noise(rng, 1.0))[..., None]
        edge_in = np.clip((inner - n_abs) * cfg.px_per_mm + 0.5, 0.0, 1.0)[..., None]
        edge_out = np.clip((outer - n_abs) * cfg.px_per_mm + 0.5, 0.0, 1.0)[..., None]
        return (edge_in * intestine + (1 - edge_in) * (edge_out * tube + (1 - edge_out) * table)).astype(np.float32)

    def marker_centers_mm(self) -> dict[int, tuple[float, float]]:
        """Centres of the markers in bench coordinates (along the axis, across it) [mm]."""
        cfg = self.config
        card = self.card_mm
        s = cfg.width / cfg.px_per_mm / 2.0 - card / 2.0 - 2.0
        n = cfg.height / cfg.px_per_mm / 2.0 - card / 2.0 - 2.0
        signs = ((-1, -1), (1, -1), (1, 1), (-1, 1))
        return {mid: (sx * s, sy * n) for mid, (sx, sy) in zip(cfg.marker_ids, signs)}

    @property
    def card_mm(self) -> float:
        """Edge of the white card a marker is printed on [mm]."""
        return self.config.marker_mm * 2.0

    def _draw_markers(self, albedo: np.ndarray) -> None:
        cfg = self.config
        dictionary = aruco_dictionary(cfg.marker_dictionary)
        cells = dictionary.markerSize + 2
        for mid, (s_c, n_c) in self.marker_centers_mm().items():
            bits = cv2.aruco.generateImageMarker(dictionary, mid, cells) > 127
            self._draw_square(albedo, s_c, n_c, self.card_mm, np.ones((1, 1), bool), _CARD_BGR, _CARD_BGR)
            self._draw_square(albedo, s_c, n_c, cfg.marker_mm, bits, _CARD_BGR, _INK_BGR)
            half = cfg.marker_mm / 2.0
            corners_mm = np.array([[-half, -half], [half, -half], [half, half], [-half, half]]) + [s_c, n_c]
            self.marker_corners[mid] = self.plane_px(corners_mm)

    def plane_px(self, bench_mm: np.ndarray) -> np.ndarray:
        """Plane pixel positions of bench points (along, across) [mm], shape (..., 2)."""
        p = np.asarray(bench_mm, dtype=np.float64)
        return self.origin + (p[..., :1] * self.along + p[..., 1:2] * self.normal) * self.config.px_per_mm

    def _draw_square(self, albedo, s_c, n_c, size_mm, bits, white, black) -> None:
        """Area-weighted drawing of a square grid of cells (``True`` = white) centred at (s, n)."""
        ppm = self.config.px_per_mm
        half_px = size_mm / 2.0 * ppm * (abs(self.along[0]) + abs(self.along[1])) + 2.0
        cx, cy = self.plane_px(np.array([s_c, n_c]))
        x0, x1 = int(np.floor(cx - half_px)), int(np.ceil(cx + half_px)) + 1
        y0, y1 = int(np.floor(cy - half_px)), int(np.ceil(cy + half_px)) + 1
        h, w = albedo.shape[:2]
        if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
            raise ValueError(
                f"marker_mm={self.config.marker_mm} does not fit in a {w}x{h} frame at px_per_mm={ppm}"
            )
        offs = (np.arange(_SUPERSAMPLE) + 0.5) / _SUPERSAMPLE - 0.5
        ys, xs = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        sx = xs[..., None, None] + offs[None, None, None, :]
        sy = ys[..., None, None] + offs[None, None, :, None]
        rel_x, rel_y = sx - self.origin[0], sy - self.origin[1]
        s = (rel_x * self.along[0] + rel_y * self.along[1]) / ppm - s_c
        n = (rel_x * self.normal[0] + rel_y * self.normal[1]) / ppm - n_c
        cells = bits.shape[0]
        inside = (np.abs(s) < size_mm / 2.0) & (np.abs(n) < size_mm / 2.0)
        col = np.clip(((s / size_mm + 0.5) * cells).astype(int), 0, cells - 1)
        row = np.clip(((n / size_mm + 0.5) * cells).astype(int), 0, cells - 1)
        white_cover = (inside & bits[row, col]).mean(axis=(2, 3))[..., None]
        black_cover = (inside & ~bits[row, col]).mean(axis=(2, 3))[..., None]
        region = albedo[y0:y1, x0:x1]
        region[:] = region * (1.0 - white_cover - black_cover) + white_cover * white + black_cover * black

    def _led_geometry(self) -> tuple[tuple[slice, slice], np.ndarray]:
        ppm = self.config.px_per_mm
        radius = self.config.led_radius_mm * ppm
        reach = int(np.ceil(radius * 2.0)) + 2
        cx, cy = self.led_center
        x0, y0 = int(cx) - reach, int(cy) - reach
        if x0 < 0 or y0 < 0 or x0 + 2 * reach + 1 > self.config.width or y0 + 2 * reach + 1 > self.config.height:
            raise ValueError(f"led_radius_mm={self.config.led_radius_mm}: the sync LED does not fit in the frame")
        ys, xs = np.mgrid[y0:y0 + 2 * reach + 1, x0:x0 + 2 * reach + 1].astype(np.float32)
        d = np.hypot(xs - cx, ys - cy)
        core = np.clip(radius - d + 0.5, 0.0, 1.0)
        glow = np.exp(-((d / radius) ** 2)) * 0.6
        return (slice(y0, y0 + 2 * reach + 1), slice(x0, x0 + 2 * reach + 1)), np.maximum(core, glow)[..., None]

    def draw_led(self, plane_u8: np.ndarray, lit_fraction: float) -> None:
        """Paint the sync LED, lit for ``lit_fraction`` of the exposure (0..1)."""
        window = self._led_window
        base = self.lit[window]
        colour = _LED_OFF_BGR + float(lit_fraction) * (_LED_ON_BGR - _LED_OFF_BGR)
        core = self._led_mask
        off_core = np.clip(core * 2.0 - 1.0, 0.0, 1.0)
        if lit_fraction <= 0.0:
            mixed = base * (1 - off_core) + off_core * _LED_OFF_BGR
        else:
            mixed = base * (1 - core) + core * colour + core * (1 - core) * lit_fraction * 0.5
        plane_u8[window] = np.round(np.clip(mixed, 0.0, 1.0) * 255.0).astype(np.uint8)

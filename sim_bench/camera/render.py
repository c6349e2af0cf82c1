"""The synthetic camera: frames (BGR uint8, timestamp) of the bench from a trajectory."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Sequence

import cv2
import numpy as np

from .capsule import CapsuleSprite
from .config import CameraConfig
from .optics import Optics
from .scene import StaticScene
from .trajectory import Trajectory

_OCCLUDER_BGR = np.array([0.30, 0.36, 0.33], np.float32)
_NOISE_BANK = 4
_NOISE_MARGIN = 32
_SYNC_SAMPLES = 64


@dataclass(frozen=True)
class FrameTruth:
    """What a frame really shows; position values are means over the exposure."""

    index: int
    t_s: float
    xc_m: float
    x_px: float
    y_px: float
    sync_fraction: float
    occluded: bool


class SyntheticCamera:
    """Renders the bench seen by a (possibly tilted, distorting, noisy) camera.

    Frame ``k`` has timestamp ``t_start + k / fps`` at the middle of its exposure.
    Static parts are drawn once at construction; per frame only the capsule window
    is drawn, then one remap (tilt, distortion), a gain (flicker), added noise from a
    pre-generated bank and optional JPEG re-encoding.
    """

    def __init__(self, config: CameraConfig | None = None):
        self.config = config or CameraConfig()
        self.scene = StaticScene(self.config)
        self.sprite = CapsuleSprite(self.config)
        self.optics = Optics(self.config)
        self._rng = np.random.default_rng(self.config.seed + 1)
        self._noise = self._noise_bank() if self.config.noise_sigma > 0 else None

    def _noise_bank(self) -> list[np.ndarray]:
        h, w = self.config.height + _NOISE_MARGIN, self.config.width + _NOISE_MARGIN
        bank = []
        for _ in range(_NOISE_BANK):
            field = np.empty((h, w, 3), np.int16)
            cv2.setRNGSeed(int(self._rng.integers(2**31)))
            sigma = float(self.config.noise_sigma)
            cv2.randn(field, (0.0, 0.0, 0.0), (sigma, sigma, sigma))
            bank.append(field)
        return bank

    def plane_position_px(self, xc_m: np.ndarray) -> np.ndarray:
        """Top-view pixel positions of the capsule centre at displacements Xc [m], shape (N, 2)."""
        xc_mm = np.atleast_1d(np.asarray(xc_m, dtype=np.float64)) * 1e3
        return self.scene.origin + xc_mm[:, None] * self.scene.along * self.config.px_per_mm

    def image_position_px(self, xc_m: np.ndarray) -> np.ndarray:
        """Image pixel positions of the capsule centre at displacements Xc [m], shape (N, 2)."""
        return self.optics.project(self.plane_position_px(xc_m))

    def marker_corners_px(self) -> dict[int, np.ndarray]:
        """Image positions of each marker's four corners (OpenCV order), id -> (4, 2) [px]."""
        return {mid: self.optics.project(c) for mid, c in self.scene.marker_corners.items()}

    def _exposure_samples(self, t: float, trajectory: Trajectory) -> np.ndarray:
        exposure = self.config.exposure
        if exposure <= 0:
            return np.array([t])
        ends = self.plane_position_px(trajectory.position(np.array([t - exposure / 2, t, t + exposure / 2])))
        travel = np.linalg.norm(ends[1] - ends[0]) + np.linalg.norm(ends[2] - ends[1])
        n = int(np.clip(np.ceil(3.0 * travel) + 1, 1, 48))
        return t - exposure / 2 + (np.arange(n) + 0.5) * exposure / n

    def render(self, t_s: float, trajectory: Trajectory, occluded: bool = False, index: int = 0) -> tuple[np.ndarray, FrameTruth]:
        """One frame at timestamp ``t_s`` [s] and the truth about it."""
        cfg = self.config
        times = self._exposure_samples(t_s, trajectory)
        xc = trajectory.position(times)
        centers = self.plane_position_px(xc)
        plane = self.scene.lit_u8.copy()
        self.sprite.render_into(plane, self.scene.lit, self.scene.illumination, centers)
        exposure = cfg.exposure
        sync_times = t_s + (np.arange(_SYNC_SAMPLES) + 0.5) / _SYNC_SAMPLES * exposure - exposure / 2
        sync_fraction = float(np.mean(trajectory.sync_on(sync_times))) if exposure > 0 else float(trajectory.sync_on(np.array([t_s]))[0])
        self.scene.draw_led(plane, sync_fraction)
        if occluded:
            self._draw_occluder(plane, centers.mean(axis=0))
        frame = self.optics.image_from_plane(plane)
        if cfg.flicker_amplitude > 0:
            gain = 1.0 + cfg.flicker_amplitude * float(np.mean(np.sin(2 * np.pi * cfg.flicker_hz * sync_times)))
            frame = cv2.convertScaleAbs(frame, alpha=gain)
        if self._noise is not None:
            field = self._noise[int(self._rng.integers(_NOISE_BANK))]
            dy, dx = self._rng.integers(0, _NOISE_MARGIN, 2)
            frame = cv2.add(frame, field[dy:dy + cfg.height, dx:dx + cfg.width], dtype=cv2.CV_8U)
        if cfg.jpeg_quality is not None:
            ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
            frame = cv2.imdecode(data, cv2.IMREAD_COLOR)
        image_px = self.optics.project(centers).mean(axis=0)
        truth = FrameTruth(index, float(t_s), float(xc.mean()), float(image_px[0]), float(image_px[1]), sync_fraction, occluded)
        return frame, truth

    def _draw_occluder(self, plane: np.ndarray, center_px: np.ndarray) -> None:
        cfg = self.config
        size = (np.array([cfg.capsule_length_mm + 10.0, cfg.capsule_diameter_mm + 14.0]) * cfg.px_per_mm).tolist()
        box = cv2.boxPoints(((float(center_px[0]), float(center_px[1])), tuple(size), -cfg.axis_deg))
        colour = tuple(float(c) for c in (_OCCLUDER_BGR * 255.0))
        cv2.fillConvexPoly(plane, np.round(box * 16).astype(np.int32), colour, cv2.LINE_AA, 4)

    def frame_times(self, duration_s: float, t_start: float = 0.0) -> np.ndarray:
        """Timestamps of the frames covering ``duration_s`` from ``t_start`` [s]."""
        n = int(np.floor(duration_s * self.config.fps + 1e-9))
        return t_start + np.arange(n) / self.config.fps

    def frames_with_truth(
        self,
        trajectory: Trajectory,
        duration_s: float | None = None,
        t_start: float = 0.0,
        occlusions: Sequence[tuple[float, float]] = (),
    ) -> Iterator[tuple[np.ndarray, FrameTruth]]:
        """Frames and their truth; ``duration_s`` defaults to the sampled trajectory's length.

        ``occlusions`` lists time intervals [s] during which something covers the capsule.
        """
        if duration_s is None:
            if trajectory.t_end is None:
                raise ValueError("duration_s is required for a live trajectory")
            duration_s = trajectory.t_end - t_start
        for k, t in enumerate(self.frame_times(duration_s, t_start)):
            hidden = any(a <= t <= b for a, b in occlusions)
            yield self.render(float(t), trajectory, hidden, k)

    def frames(self, trajectory: Trajectory, duration_s: float | None = None, t_start: float = 0.0,
               occlusions: Sequence[tuple[float, float]] = ()) -> Iterator[tuple[np.ndarray, float]]:
        """Frames as (BGR uint8 image, timestamp [s]) pairs, the interface of a camera."""
        for frame, truth in self.frames_with_truth(trajectory, duration_s, t_start, occlusions):
            yield frame, truth.t_s

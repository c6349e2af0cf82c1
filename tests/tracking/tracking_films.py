"""Rendering test films with known truth into real video files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory, write_video


@dataclass
class Film:
    path: Path
    camera: SyntheticCamera
    truth_px: np.ndarray
    truth_mm: np.ndarray
    truth_t: np.ndarray
    occluded: np.ndarray
    sync_s: float


def film(directory: Path, name: str, config: CameraConfig, t, x_m, sync_s: float, duration_s: float,
         codec: str = "MJPG", quality: int = 95, occlusions=()) -> Film:
    camera = SyntheticCamera(config)
    t = np.asarray(t)
    written = write_video(camera, Trajectory(t, x_m, sync=t >= sync_s), directory / f"{name}.avi",
                          duration_s=duration_s, codec=codec, quality=quality, occlusions=occlusions)
    truth = written.truth
    return Film(written.path, camera, np.array([[r.x_px, r.y_px] for r in truth]),
                np.array([r.xc_m for r in truth]) * 1e3, np.array([r.t_s for r in truth]),
                np.array([r.occluded for r in truth]), sync_s)


def ramp(v_m_s: float, start_s: float, end_s: float = 10.0):
    t = np.linspace(0.0, end_s, 4001)
    return t, np.where(t > start_s, v_m_s * (t - start_s), 0.0)

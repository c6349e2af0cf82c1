"""The engine's tracker: ``tracking.track_video`` on a trial's frames, aligned to the first pulse."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from rig.ports.analysis import TrackedTrial
from rig.ports.rig import Frame
from tracking import track_video
from tracking.kinematics import average_velocity


class VideoTracker:
    """Tracks the capsule in the frames of one trial.

    Time zero is the first excitation pulse: the sync LED's first lighting when the
    tracker sees it, else the host time the PWM source reported the start. v_avg is
    eq. 14 over the trial's window with the tracker's uncertainty (positions at both
    ends and the scale), between the first and the last tracked frame inside the window,
    so that both ends are measured positions rather than interpolated between frames.
    """

    def __init__(self, marker_mm: float = 10.0):
        self.marker_mm = marker_mm

    def track(self, frames: Sequence[Frame], pulse_start_host: float, window: tuple[float, float]) -> TrackedTrial:
        result = track_video([(image, t) for image, t in frames], marker_mm=self.marker_mm)
        frame_times = np.asarray(result.frame_time_s, dtype=float)
        t0_host = float(result.sync_time_s) if result.sync_time_s is not None else pulse_start_host
        t = frame_times - t0_host
        x = np.asarray(result.x_mm, dtype=float) * 1e-3
        sigma = np.asarray(result.sigma_x_mm, dtype=float) * 1e-3
        start, end = frame_window(t[np.isfinite(x)], window)
        v = average_velocity(t, x, sigma, start, end, result.scale_rel_sigma)
        return TrackedTrial(
            t=t,
            x=x,
            y=np.asarray(result.y_mm, dtype=float) * 1e-3,
            confidence=np.asarray(result.confidence, dtype=float),
            uncertainty=sigma,
            lost=np.asarray(result.lost, dtype=bool),
            velocity=v.value,
            velocity_uncertainty=v.sigma,
            window=(start, end),
            t0_host=t0_host,
            mm_per_px=float(result.mm_per_px),
            x_px=np.asarray(result.x_px, dtype=float),
            y_px=np.asarray(result.y_px, dtype=float),
        )


def frame_window(times: np.ndarray, window: tuple[float, float]) -> tuple[float, float]:
    """The first and last of ``times`` [s] inside ``window`` [s]; the window itself when
    fewer than two frames fall inside it."""
    inside = times[(times >= window[0] - 1e-9) & (times <= window[1] + 1e-9)]
    if inside.size < 2:
        return window
    return float(inside[0]), float(inside[-1])

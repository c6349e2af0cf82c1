"""The engine's tracker: ``tracking.track_video`` on a trial's frames, aligned to the first pulse."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from rig.analysis import TrackedTrial
from rig.rig import Frame
from tracking import track_video
from tracking.kinematics import average_velocity


class VideoTracker:
    """Tracks the capsule in the frames of one trial.

    Time zero is the first excitation pulse: the sync LED's first lighting when the
    tracker sees it, else the host time the PWM source reported the start. v_avg is
    eq. 14 over the trial's window with the tracker's uncertainty (positions at both
    ends and the scale).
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
        end = min(window[1], float(t[np.isfinite(x)][-1])) if np.isfinite(x).any() else window[1]
        v = average_velocity(t, x, sigma, window[0], end, result.scale_rel_sigma)
        return TrackedTrial(
            t=t,
            x=x,
            y=np.asarray(result.y_mm, dtype=float) * 1e-3,
            confidence=np.asarray(result.confidence, dtype=float),
            uncertainty=sigma,
            lost=np.asarray(result.lost, dtype=bool),
            velocity=v.value,
            velocity_uncertainty=v.sigma,
            window=(window[0], end),
            t0_host=t0_host,
            mm_per_px=float(result.mm_per_px),
        )

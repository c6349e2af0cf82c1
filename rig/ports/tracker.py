"""The engine's tracker: :class:`tracking.live.LiveTracker` on a trial's frames as they
arrive, its final track aligned to the first pulse."""

from __future__ import annotations

from typing import Iterable

import numpy as np

from rig.ports.analysis import LivePosition, TrackedTrial
from rig.ports.rig import Frame
from tracking.kinematics import average_velocity
from tracking.live import LiveTracker

SYNC_SEARCH_FRAMES = 1200
"""Frames from the start of filming within which the sync LED must first light (the
engine starts the excitation a fraction of a second after the camera)."""


class VideoTracker:
    """Tracks the capsule in the frames of one trial (:meth:`session`, fed live).

    Time zero is the first excitation pulse: the sync LED's first lighting when the
    tracker sees it, else the host time the PWM source reported the start. v_avg is
    eq. 14 over the trial's window with the tracker's uncertainty (positions at both
    ends and the scale), between the first and the last tracked frame inside the window,
    so that both ends are measured positions rather than interpolated between frames.
    """

    def __init__(self, marker_mm: float = 10.0):
        self.marker_mm = marker_mm

    def session(self) -> "VideoTrackingSession":
        return VideoTrackingSession(LiveTracker(marker_mm=self.marker_mm, sync_frames=SYNC_SEARCH_FRAMES))

    def track(self, frames: Iterable[Frame], pulse_start_host: float, window: tuple[float, float]) -> TrackedTrial:
        """A whole trial's frames at once: what a live session fed with them gives."""
        session = self.session()
        for image, t in frames:
            session.add(image, t)
        return session.result(pulse_start_host, window)


class VideoTrackingSession:
    """One trial's :class:`LiveTracker`, speaking SI."""

    def __init__(self, live: LiveTracker):
        self._live = live

    @property
    def frames(self) -> int:
        return self._live.frames

    def add(self, image: np.ndarray, t_host: float) -> LivePosition:
        fix = self._live.add(image, t_host)
        return LivePosition(frame=fix.frame, t_host=fix.t_s, x=fix.x_mm * 1e-3, y=fix.y_mm * 1e-3,
                            uncertainty=fix.sigma_x_mm * 1e-3, x_px=fix.x_px, y_px=fix.y_px,
                            confidence=fix.confidence, lost=fix.lost)

    def result(self, pulse_start_host: float, window: tuple[float, float]) -> TrackedTrial:
        result = self._live.result()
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

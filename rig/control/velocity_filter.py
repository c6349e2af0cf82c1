"""The capsule's measured speed from tracked positions: a least-squares slope over whole drive periods.

The capsule does not move smoothly: each drive period it steps forward (and, near the back
stop, partly back), then sticks. Its position is a ramp at V_avg plus a ripple that repeats
every period, sampled by a camera that is not synchronised with the drive (at 60 fps a
35 ms period is seen at a different phase in each frame). The filter fits a straight line,
weighted by each frame's 1/σ², to the frames of the last ``n`` whole drive periods and takes
its slope:

- a ramp gives its slope exactly whatever the sampling, and the periodic ripple averages
  out over whole periods, its residue falling as 1/n²: on the default twin at T = 35 ms
  and 60 fps the slope's standard deviation about the truth is 0.05 mm/s over 7 periods,
  0.027 over 10 and 0.009 over 14 (2.3 mm/s);
- tracker noise σ [m] enters as σ·√(12 / (N·W²)) for N frames over W seconds (0.02 mm/s
  for σ = 0.01 mm, 60 fps, W = 0.35 s);
- it responds to a speed change within one window, and keeps no state beyond the window,
  so a lost frame or a retuned period changes nothing but the frames it holds.

An alpha-beta filter would need its gains tuned against the ripple it cannot model, and
lags the same way; the window's length is the one choice here.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class VelocityFilter:
    """Sliding-window weighted least-squares slope of position [m] against time [s].

    ``window_s`` [s] is the nominal averaging time; the window used holds the whole number of
    drive periods closest to it (at least ``min_periods``).
    """

    def __init__(self, window_s: float = 0.35, min_periods: int = 2):
        if not window_s > 0 or min_periods < 1:
            raise ValueError(f"window_s={window_s} must be > 0 and min_periods={min_periods} >= 1")
        self.window_s, self.min_periods = float(window_s), int(min_periods)
        self._frames: deque[tuple[float, float, float]] = deque()
        self._first_t: float | None = None
        self._keep_s = 2.0 * self.window_s

    def window(self, period_s: float) -> float:
        """The averaging window [s] for drive period ``period_s`` [s]: whole periods."""
        return max(self.min_periods, round(self.window_s / period_s)) * period_s

    def add(self, t_s: float, position_m: float, sigma_m: float | None = None) -> None:
        """One tracked frame: time [s], position [m] and its standard uncertainty [m] (None: equal weights).
        Frames must come in time order; a frame without a finite position is ignored."""
        if not math.isfinite(position_m):
            return
        weight = 1.0 if sigma_m is None or not sigma_m > 0 else 1.0 / sigma_m**2
        if self._first_t is None:
            self._first_t = t_s
        self._frames.append((t_s, position_m, weight))
        while self._frames[0][0] < t_s - self._keep_s:
            self._frames.popleft()

    def velocity(self, t_s: float, period_s: float) -> float | None:
        """The slope [m/s] over the window of whole drive periods of ``period_s`` [s] ending at
        ``t_s`` [s], or None until frames span a whole window (with at least 3 in it)."""
        window = self.window(period_s)
        self._keep_s = max(self._keep_s, 2.0 * window)
        if self._first_t is None or t_s - self._first_t < window * (1.0 - 1e-9):
            return None
        rows = np.array([f for f in self._frames if t_s - window < f[0] <= t_s])
        if rows.shape[0] < 3:
            return None
        t, x, w = rows[:, 0], rows[:, 1], rows[:, 2]
        t_mean = np.sum(w * t) / np.sum(w)
        dt = t - t_mean
        spread = np.sum(w * dt * dt)
        if not spread > 0:
            return None
        return float(np.sum(w * dt * x) / spread)

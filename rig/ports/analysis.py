"""What the engine asks of tracking and of the model, per trial (SI units)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np



@dataclass(frozen=True)
class TrackedTrial:
    """The capsule's track over one trial.

    ``t`` [s] since the first excitation pulse; ``x``, ``y`` [m] (x along the coil axis,
    from the position in the first frame); ``uncertainty`` [m] per frame; ``lost`` per
    frame; ``velocity`` and ``velocity_uncertainty`` [m/s] are v_avg by eq. 14 over
    ``window`` [s]; ``t0_host`` the host time of the first pulse [s]; ``x_px``, ``y_px``
    the capsule's image position per frame [px], when the tracker gives it.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    confidence: np.ndarray
    uncertainty: np.ndarray
    lost: np.ndarray
    velocity: float
    velocity_uncertainty: float
    window: tuple[float, float]
    t0_host: float
    mm_per_px: float
    x_px: np.ndarray | None = None
    y_px: np.ndarray | None = None

    @property
    def frames(self) -> int:
        return int(self.t.size)

    @property
    def frames_lost(self) -> int:
        return int(np.count_nonzero(self.lost))


@dataclass(frozen=True)
class LivePosition:
    """One frame's capsule position as soon as it is tracked.

    ``frame`` counts from 0 in the trial; ``t_host`` [s, host monotonic] is the frame's
    timestamp; ``x``, ``y`` [m] from the first frame's position and ``uncertainty`` [m]
    (NaN when ``lost``); ``x_px``, ``y_px`` the image position; ``confidence`` the match's
    normalised correlation (0..1); ``arrived_host`` [s, host monotonic] when the frame
    reached the rig, if known.
    """

    frame: int
    t_host: float
    x: float
    y: float
    uncertainty: float
    x_px: float
    y_px: float
    confidence: float
    lost: bool
    arrived_host: float | None = None


class TrackingSession(Protocol):
    """One trial's tracking, fed frame by frame as the camera delivers them."""

    def add(self, image: np.ndarray, t_host: float) -> LivePosition:
        """Track one frame taken at host time ``t_host`` [s]."""

    def result(self, pulse_start_host: float, window: tuple[float, float]) -> TrackedTrial:
        """The whole track so far; ``window`` [s] relative to the first pulse, whose host time
        ``pulse_start_host`` [s] is the fallback when no sync LED is seen."""


class Tracker(Protocol):
    def session(self) -> TrackingSession:
        """A new trial's tracking."""


@dataclass(frozen=True)
class Prediction:
    """The model's steady state: V_avg [m/s], A_f [N], whether the magnet hits an end stop,
    the orbit's period in excitation periods, and the solver's word on convergence."""

    velocity: float
    max_force: float
    impacting: bool
    period_multiplicity: int = 1
    converged: bool = True
    message: str = ""


class Predictor(Protocol):
    def warm_up(self) -> None:
        """Make the first prediction as fast as the later ones (compile what it needs)."""

    def predict(self, period: float, duty: float, force: float, time_constant: float = 0.0) -> Prediction:
        """The steady state at period [s], duty [-], force [N] and coil time constant [s]."""

    def as_measured(self, period: float, duty: float, force: float, time_constant: float, window: tuple[float, float]) -> float:
        """V_avg [m/s] over ``window`` [s] of a run from rest."""

    def displacement(self, period: float, duty: float, force: float, t_end: float, sample_rate: float,
                     time_constant: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Model capsule displacement X_c [m] against time [s] from rest."""

"""The capsule model's prediction for a trial, at the period, duty and force actually run."""

from __future__ import annotations

import threading
from functools import lru_cache

import numpy as np

from rig.analysis import Prediction
from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams


class ModelPredictor:
    """V_avg, A_f and impacting from ``sim_bench.model.steady_state`` (from rest), cached."""

    def __init__(self, params: ModelParams):
        self.params = params
        self._lock = threading.Lock()
        self._cached = lru_cache(maxsize=4096)(self._solve)

    def _solve(self, period: float, duty: float, force: float) -> Prediction:
        orbit = steady_state(self.params, Excitation(period=period, duty=duty, force=force))
        return Prediction(
            velocity=orbit.velocity,
            max_force=orbit.max_force,
            impacting=orbit.touches_k1 or orbit.touches_k2,
            period_multiplicity=orbit.multiplicity,
            converged=orbit.converged,
        )

    def predict(self, period: float, duty: float, force: float) -> Prediction:
        """The steady state at period [s], duty [-], force [N] (rounded to 1 ns, 1e-9, 1 nN)."""
        with self._lock:
            return self._cached(round(period, 9), round(duty, 9), round(force, 9))

    def displacement(self, period: float, duty: float, force: float, t_end: float, sample_rate: float) -> tuple[np.ndarray, np.ndarray]:
        """Model capsule displacement X_c [m] from rest against time [s], forcing on at t = 0."""
        from sim_bench.model.simulate import simulate

        run = simulate(self.params, Excitation(period=period, duty=duty, force=force), t_end, sample_rate=sample_rate)
        return run.t, run.xc - run.xc[0]

    def curve(self, periods: np.ndarray, duty: float, force: float) -> list[Prediction]:
        """Predictions along a period axis (for report curves)."""
        return [self.predict(float(p), duty, force) for p in periods]

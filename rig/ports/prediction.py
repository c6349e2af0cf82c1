"""The capsule model's prediction for a trial: the steady state at the excitation the bench
delivered, and the average velocity over the trial's own window from rest, as measured."""

from __future__ import annotations

import threading
from functools import lru_cache

import numpy as np

from rig.ports.analysis import Prediction
from sim_bench.model import steady_state, warm_up
from sim_bench.model.simulate import simulate
from sim_bench.model.window import window_velocity
from sim_bench.params import Excitation, ModelParams


class ModelPredictor:
    """Model predictions with the parameters in force, cached (arguments rounded to 1 ns,
    1e-9, 1 nN, 1 ns)."""

    def __init__(self, params: ModelParams):
        self.params = params
        self._lock = threading.Lock()
        self._steady = lru_cache(maxsize=4096)(self._solve)
        self._windowed = lru_cache(maxsize=4096)(self._window)

    def _solve(self, period: float, duty: float, force: float, time_constant: float) -> Prediction:
        orbit = steady_state(self.params, Excitation(period=period, duty=duty, force=force, time_constant=time_constant))
        return Prediction(
            velocity=orbit.velocity,
            max_force=orbit.max_force,
            impacting=orbit.touches_k1 or orbit.touches_k2,
            period_multiplicity=orbit.multiplicity,
            converged=orbit.converged,
            message=orbit.message,
        )

    def _window(self, period: float, duty: float, force: float, time_constant: float, t0: float, t1: float) -> float:
        return window_velocity(self.params, Excitation(period=period, duty=duty, force=force, time_constant=time_constant), (t0, t1))

    def warm_up(self) -> None:
        """Compile the model's kernels now rather than at the first prediction."""
        warm_up(self.params)
        self._window(0.03, 0.8, 6.8e-3, 1e-3, 0.03, 0.06)

    def predict(self, period: float, duty: float, force: float, time_constant: float = 0.0) -> Prediction:
        """The steady state at period [s], duty [-], force [N], coil time constant [s]."""
        with self._lock:
            return self._steady(round(period, 9), round(duty, 9), round(force, 9), round(time_constant, 9))

    def as_measured(self, period: float, duty: float, force: float, time_constant: float, window: tuple[float, float]) -> float:
        """V_avg [m/s] over ``window`` [s] from rest, the way a trial measures it."""
        with self._lock:
            return self._windowed(round(period, 9), round(duty, 9), round(force, 9), round(time_constant, 9),
                                  round(window[0], 9), round(window[1], 9))

    def displacement(self, period: float, duty: float, force: float, t_end: float, sample_rate: float,
                     time_constant: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Model capsule displacement X_c [m] from rest against time [s], forcing on at t = 0."""
        run = simulate(self.params, Excitation(period=period, duty=duty, force=force, time_constant=time_constant), t_end,
                       sample_rate=sample_rate)
        return run.t, run.xc - run.xc[0]

    def curve(self, periods: np.ndarray, duty: float, force: float, time_constant: float = 0.0) -> list[Prediction]:
        """Steady states along a period axis (for report curves)."""
        return [self.predict(float(p), duty, force, time_constant) for p in periods]

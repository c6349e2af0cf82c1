"""The fastest setting in a box: Bayesian optimisation with the model as the prior mean.

A Gaussian process (scikit-learn) models the residual measured − model V_avg over the
box in unit coordinates, so that where nothing was measured the surrogate is the model;
it is refitted after every measured trial (each trial's own velocity uncertainty as its
noise, plus a fitted white noise for the trial-to-trial scatter). The next trial goes
where the upper confidence bound mean + 2 sigma is highest among candidate points
evenly spread over the box, leaving out those whose model A_f exceeds ``max_force_mN``.
Candidates are fixed points, so the search repeats a setting whenever its noise keeps
that bound highest. It stops at the budget, or earlier once the optimum's 95 % interval
(from the surrogate and from its own repeats, at least two) is within
``relative_tolerance`` of its velocity and no candidate's 95 % upper bound beats it by
more than that. The optimum is the measured setting of highest posterior
mean.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Generator

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

from rig.engine.plan import Prior, TrialSpec
from rig.adaptive.search_box import Proposals, SearchBox

CANDIDATES_PER_AXIS = {1: 81, 2: 21, 3: 9}
"""Candidate points per free parameter, by the box's number of free parameters."""
UCB_SIGMAS = 2.0
"""Width of the upper confidence bound that picks the next trial [standard deviations]."""
Z95 = 1.96
FIT_FROM = 4
"""Observations from which the kernel's hyperparameters are fitted (fixed before)."""


def candidate_units(dimensions: int) -> np.ndarray:
    """Candidate points in unit coordinates, a full grid over [0, 1]^dimensions, (n, dimensions)."""
    axis = np.linspace(0.0, 1.0, CANDIDATES_PER_AXIS[dimensions])
    return np.stack([g.ravel() for g in np.meshgrid(*[axis] * dimensions, indexing="ij")], axis=1)


class ResidualSurrogate:
    """A Gaussian process over unit coordinates for residuals in units of ``scale`` [m/s]."""

    def __init__(self, dimensions: int, scale: float, seed: int):
        self.scale = scale
        self.seed = seed
        self.kernel = (ConstantKernel(0.04, (1e-4, 1.0))
                       * Matern(length_scale=np.full(dimensions, 0.2), length_scale_bounds=(0.05, 1.0), nu=2.5)
                       + WhiteKernel(4e-3, (1e-4, 0.25)))
        self.process: GaussianProcessRegressor | None = None

    def fit(self, units: np.ndarray, residuals: np.ndarray, variances: np.ndarray) -> None:
        """Condition on residuals [m/s] measured at ``units`` with their own variances [m²/s²].
        From FIT_FROM observations on the hyperparameters are fitted, each fit starting
        from the last; at their bounds they are expected with few trials, not warned about."""
        process = GaussianProcessRegressor(
            self.kernel, alpha=variances / self.scale**2 + 1e-10, normalize_y=False,
            optimizer="fmin_l_bfgs_b" if len(residuals) >= FIT_FROM else None,
            n_restarts_optimizer=1 if len(residuals) == FIT_FROM else 0, random_state=self.seed,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            self.process = process.fit(units, residuals / self.scale)
        if len(residuals) >= FIT_FROM:
            self.kernel = self.process.kernel_

    @property
    def noise(self) -> float:
        """The fitted trial-to-trial scatter's variance [m²/s²] (beyond each trial's own)."""
        return float(self.process.kernel_.k2.noise_level) * self.scale**2

    def predict(self, units: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residual mean [m/s] and standard deviation of that mean [m/s] (without the noise)."""
        mean, std = self.process.predict(units, return_std=True)
        latent = np.sqrt(np.maximum(std**2 - self.process.kernel_.k2.noise_level, 0.0))
        return mean * self.scale, latent * self.scale


@dataclass
class Observations:
    """Measured trials: candidate index, velocity [m/s] and its own variance [m²/s²]."""

    candidate: list[int]
    velocity: list[float]
    variance: list[float]

    def add(self, candidate: int, result: dict) -> None:
        """Keep a trial's result (edge units) when it measured a velocity."""
        if result.get("status") != "ok" or result.get("velocity_mm_s") is None:
            return
        self.candidate.append(candidate)
        self.velocity.append(result["velocity_mm_s"] * 1e-3)
        self.variance.append((result.get("velocity_uncertainty_mm_s") or 0.0) ** 2 * 1e-6)

    def at(self, candidate: int) -> list[int]:
        """Positions of the trials measured at ``candidate``."""
        return [i for i, c in enumerate(self.candidate) if c == candidate]


def fastest_setting(box: SearchBox, prior: Prior) -> Generator[TrialSpec, dict, dict]:
    """The ``max_velocity`` procedure (see the module): yields trials inside ``box``,
    receives their results, returns ``{"optimum": {...}}`` in edge units (``None`` when no
    trial measured a velocity or no candidate respects ``max_force_mN``)."""
    adaptive = box.adaptive
    units = candidate_units(box.dimensions)
    points = [box.point(u) for u in units]
    predictions = [prior(*point) for point in points]
    model = np.array([p.velocity for p in predictions])
    limit = np.inf if adaptive.max_force_mN is None else adaptive.max_force_mN * 1e-3
    allowed = np.flatnonzero([p.max_force <= limit for p in predictions])
    if allowed.size == 0:
        return {"optimum": None}
    surrogate = ResidualSurrogate(box.dimensions, max(float(np.max(np.abs(model[allowed]))), 1e-4), box.seed)
    seen = Observations([], [], [])
    proposals = Proposals(box)
    stopped = "budget"
    for _ in range(adaptive.budget):
        if seen.velocity:
            mean, std = _posterior(surrogate, units, model, seen)
            if _tight(mean, std, allowed, surrogate, seen, adaptive.relative_tolerance):
                stopped = "interval"
                break
            choice = int(allowed[np.argmax(mean[allowed] + UCB_SIGMAS * std[allowed])])
        else:
            choice = int(allowed[np.argmax(model[allowed])])
        result = yield proposals.propose(points[choice])
        seen.add(choice, result)
    if not seen.velocity:
        return {"optimum": None}
    mean, std = _posterior(surrogate, units, model, seen)
    best = _incumbent(mean, seen)
    return {"optimum": _optimum(points[best], best, mean, model, surrogate, seen, stopped)}


def _posterior(surrogate: ResidualSurrogate, units: np.ndarray, model: np.ndarray,
               seen: Observations) -> tuple[np.ndarray, np.ndarray]:
    """Posterior V_avg mean and standard deviation [m/s] at every candidate."""
    index = np.array(seen.candidate)
    surrogate.fit(units[index], np.array(seen.velocity) - model[index], np.array(seen.variance))
    residual, std = surrogate.predict(units)
    return model + residual, std


def _incumbent(mean: np.ndarray, seen: Observations) -> int:
    """The measured candidate of highest posterior mean."""
    measured = np.unique(seen.candidate)
    return int(measured[np.argmax(mean[measured])])


def _tight(mean: np.ndarray, std: np.ndarray, allowed: np.ndarray, surrogate: ResidualSurrogate,
           seen: Observations, tolerance: float) -> bool:
    """Whether the incumbent, measured at least twice, is known to ``tolerance`` of its
    velocity and no candidate may beat it by more."""
    best = _incumbent(mean, seen)
    margin = tolerance * abs(mean[best])
    own = seen.at(best)
    if len(own) < 2:
        return False
    half = Z95 * max(std[best], _standard_error(own, surrogate, seen))
    return bool(half <= margin and np.max(mean[allowed] + Z95 * std[allowed]) <= mean[best] + margin)


def _standard_error(own: list[int], surrogate: ResidualSurrogate, seen: Observations) -> float:
    """Standard error [m/s] of the mean of the trials ``own``: each trial's variance plus
    the fitted scatter, the spread of the trials themselves when it is larger."""
    velocities = np.array([seen.velocity[i] for i in own])
    variance = np.mean([seen.variance[i] for i in own]) + surrogate.noise
    if len(own) > 1:
        variance = max(variance, float(np.var(velocities, ddof=1)))
    return float(np.sqrt(variance / len(own)))


def _optimum(point: tuple[float, float, float], best: int, mean: np.ndarray, model: np.ndarray,
             surrogate: ResidualSurrogate, seen: Observations, stopped: str) -> dict:
    """The optimum in edge units: the measured mean at the incumbent setting and its standard error."""
    own = seen.at(best)
    return {
        "period_ms": point[0] * 1e3, "duty": point[1], "force_mN": point[2] * 1e3,
        "velocity_mm_s": float(np.mean([seen.velocity[i] for i in own])) * 1e3,
        "velocity_uncertainty_mm_s": _standard_error(own, surrogate, seen) * 1e3,
        "trials": len(own),
        "surrogate_velocity_mm_s": float(mean[best]) * 1e3,
        "model_velocity_mm_s": float(model[best]) * 1e3,
        "stopped": stopped,
    }

"""The fastest setting in a box: Bayesian optimisation with the model as the prior mean.

A Gaussian process (scikit-learn) models the residual measured − model V_avg over the
box in unit coordinates, so that where nothing was measured the surrogate is the model;
it is refitted after every measured trial. Its covariance has three parts:

- a smooth residual (Matern, fitted), the model being wrong by a slowly varying amount;
- a displaced model (:class:`DisplacedModel`, not fitted): the model's V_avg jumps where
  its orbit changes (a bifurcation: impacting or not, period doubling), and a model
  whose parameters are off puts those jumps in the wrong place, so the residual steps
  there by as much as the model does. Its size at a point is the root-mean-square
  change of the model within ``FEATURE_SHIFT`` of it, so the low side of a cliff is about
  as uncertain as the cliff is high, and a trial on one side tells little about the
  other;
- the trial-to-trial scatter (white), besides each trial's own velocity uncertainty:
  the spread of repeated settings pooled with a prior ``SCATTER``
  (:func:`pooled_scatter`), not fitted by the likelihood, which with distinct settings
  cannot tell scatter from the function and drives it to its bound.

The next trial goes where the upper confidence bound mean + 2 sigma is highest among
candidate points evenly spread over the box, leaving out those whose model A_f exceeds
``max_force_mN``. Candidates are fixed points, so the search repeats a setting whenever
its noise keeps that bound highest; the last trial of the budget repeats the incumbent
when it has been measured only once, so that a lead won by one lucky trial is checked
(the optimum may then move to another setting). It stops at the budget, or earlier once the optimum's 95 % interval (from the surrogate and from its
own repeats, at least two) is within ``relative_tolerance`` of its velocity and no
candidate's 95 % upper bound beats it by more than that. The optimum is the measured
setting of highest posterior mean.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass
from typing import Generator

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Kernel, Matern, WhiteKernel

from rig.engine.plan import Prior, TrialSpec
from rig.adaptive.search_box import Proposals, SearchBox

CANDIDATES_PER_AXIS = {1: 81, 2: 21, 3: 9}
"""Candidate points per free parameter, by the box's number of free parameters."""
UCB_SIGMAS = 2.0
"""Width of the upper confidence bound that picks the next trial [standard deviations]."""
Z95 = 1.96
FIT_FROM = 4
"""Observations from which the kernel's hyperparameters are fitted (fixed before)."""
FEATURE_SHIFT = 0.1
"""How far the truth's features (a bifurcation, a resonance) may lie from the model's,
and over how far one displacement holds, in unit coordinates of the box [-]."""
SCATTER = 4e-3
"""Prior trial-to-trial scatter variance, the scatter until a setting is repeated, in
units of the velocity scale squared [-] (a standard deviation of 6 % of the box's
fastest model velocity)."""
SCATTER_WEIGHT = 2.0
"""Degrees of freedom the prior scatter SCATTER counts as against the repeats' [-]."""
SCATTER_FLOOR = 1e-4
"""Lowest scatter variance, in units of the velocity scale squared [-]."""


def candidate_units(dimensions: int) -> np.ndarray:
    """Candidate points in unit coordinates, a full grid over [0, 1]^dimensions, (n, dimensions)."""
    axis = np.linspace(0.0, 1.0, CANDIDATES_PER_AXIS[dimensions])
    return np.stack([g.ravel() for g in np.meshgrid(*[axis] * dimensions, indexing="ij")], axis=1)


def displacements(model: np.ndarray, per_axis: int, dimensions: int, radius: float) -> np.ndarray:
    """The model's error at every candidate if its map were displaced: column j is
    model(x + d_j) − model(x) [m/s] for each grid offset d_j within ``radius`` per axis
    (unit coordinates, at least one grid step; the map held at the box's edge), (n, offsets)."""
    grid = model.reshape((per_axis,) * dimensions)
    reach = max(1, int(round(radius * (per_axis - 1))))
    columns = []
    for offset in itertools.product(range(-reach, reach + 1), repeat=dimensions):
        index = np.meshgrid(*[np.clip(np.arange(per_axis) + o, 0, per_axis - 1) for o in offset], indexing="ij")
        columns.append((grid[tuple(index)] - grid).ravel())
    return np.stack(columns, axis=1)


class DisplacedModel(Kernel):
    """Covariance of the model's error when its features (a bifurcation, a resonance) lie
    displaced by an unknown offset: the mean over offsets of e_j(x) e_j(x'), ``errors``
    being e_j at every candidate of a full grid of ``per_axis`` points per axis (as
    :func:`candidate_units`, scaled velocity), each times a Matern of ``length_scale``
    [unit coordinates] so that one displacement holds only locally. A residual drawn
    from it steps where the model steps. Inputs are candidate points in unit
    coordinates; nothing is fitted."""

    def __init__(self, errors: np.ndarray, per_axis: int, length_scale: float):
        self.errors = errors
        self.per_axis = per_axis
        self.length_scale = length_scale

    def _rows(self, X: np.ndarray) -> np.ndarray:
        """The model's errors e_j at the candidates ``X``, (n, offsets)."""
        index = np.rint(np.atleast_2d(X) * (self.per_axis - 1)).astype(int)
        return self.errors[np.ravel_multi_index(tuple(index.T), (self.per_axis,) * index.shape[1])]

    def __call__(self, X, Y=None, eval_gradient=False):
        """The covariance [scaled velocity²] between the candidates ``X`` and ``Y`` (``X``
        when None), with an empty gradient when asked (nothing to fit)."""
        X = np.atleast_2d(X)
        other = X if Y is None else np.atleast_2d(Y)
        left, right = self._rows(X), self._rows(other)
        covariance = left @ right.T / self.errors.shape[1] * Matern(self.length_scale, "fixed", nu=2.5)(X, other)
        if eval_gradient:
            return covariance, np.empty((left.shape[0], left.shape[0], 0))
        return covariance

    def diag(self, X):
        """The variance [scaled velocity²] at each candidate of ``X``."""
        return np.mean(self._rows(X) ** 2, axis=1)

    def is_stationary(self):
        """Not stationary: the variance follows the model's local change."""
        return False

    def __repr__(self):
        """Its number of offsets (the errors themselves are too many to print)."""
        return f"DisplacedModel(offsets={self.errors.shape[1]})"


def pooled_scatter(units: np.ndarray, values: np.ndarray, variances: np.ndarray) -> float:
    """Trial-to-trial scatter variance beyond each trial's own, in the units of ``values``
    squared: the spread of the repeats about their setting's mean (less the trials' own
    ``variances``), pooled with SCATTER as if that had SCATTER_WEIGHT degrees of freedom,
    at least SCATTER_FLOOR. Without repeats it is SCATTER: distinct settings alone cannot
    tell scatter from the function."""
    _, group = np.unique(units, axis=0, return_inverse=True)
    group = group.ravel()
    counts = np.bincount(group)
    means = np.bincount(group, weights=values) / counts
    own = np.bincount(group, weights=variances) / counts
    squares = float(np.sum((values - means[group]) ** 2) - np.sum((counts - 1) * own))
    freedom = len(values) - len(counts)
    return max((SCATTER_WEIGHT * SCATTER + squares) / (SCATTER_WEIGHT + freedom), SCATTER_FLOOR)


class ResidualSurrogate:
    """A Gaussian process over unit coordinates for residuals in units of ``scale`` [m/s]."""

    def __init__(self, dimensions: int, scale: float, seed: int, errors: np.ndarray):
        """``errors``: the model's errors under displacement at every candidate [m/s]
        (see :func:`displacements`)."""
        self.scale = scale
        self.seed = seed
        self.kernel = (ConstantKernel(0.04, (1e-4, 1.0))
                       * Matern(length_scale=np.full(dimensions, 0.2), length_scale_bounds=(0.05, 1.0), nu=2.5)
                       + DisplacedModel(errors / scale, CANDIDATES_PER_AXIS[dimensions], FEATURE_SHIFT)
                       + WhiteKernel(SCATTER, "fixed"))
        self.process: GaussianProcessRegressor | None = None

    def fit(self, units: np.ndarray, residuals: np.ndarray, variances: np.ndarray) -> None:
        """Condition on residuals [m/s] measured at ``units`` with their own variances [m²/s²].
        The scatter is :func:`pooled_scatter` of the repeats; from FIT_FROM observations on
        the other hyperparameters are fitted, each fit starting from the last; at their
        bounds they are expected with few trials, not warned about."""
        scatter = pooled_scatter(units, residuals / self.scale, variances / self.scale**2)
        process = GaussianProcessRegressor(
            self.kernel.set_params(k2__noise_level=scatter), alpha=variances / self.scale**2 + 1e-10, normalize_y=False,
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
        """The trial-to-trial scatter's variance [m²/s²] (beyond each trial's own, see :func:`pooled_scatter`)."""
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
    errors = displacements(model, CANDIDATES_PER_AXIS[box.dimensions], box.dimensions, FEATURE_SHIFT)
    surrogate = ResidualSurrogate(box.dimensions, max(float(np.max(np.abs(model[allowed]))), 1e-4), box.seed, errors)
    seen = Observations([], [], [])
    proposals = Proposals(box)
    stopped = "budget"
    for left in range(adaptive.budget, 0, -1):
        if seen.velocity:
            mean, std = _posterior(surrogate, units, model, seen)
            if _tight(mean, std, allowed, surrogate, seen, adaptive.relative_tolerance):
                stopped = "interval"
                break
            best = _incumbent(mean, seen)
            if left == 1 and len(seen.at(best)) == 1:
                choice = best
            else:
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

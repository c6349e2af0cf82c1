"""Model parameters fitted to recorded trials: the problem and its least-squares fit.

Each trial is simulated from rest with its delivered excitation at its tracked frames'
times; the residual of a frame is (x_measured − X_c,model − offset) / σ_frame with σ the
tracker's per-frame uncertainty and the offset, the tracker's zero, profiled out per
trial (its weighted mean). A trial without tracked frames contributes its V_avg instead,
(v − v_model) / σ_v over its window. The model is the exact event-driven solver for
Coulomb friction, the fixed-step velocity-law model (:mod:`sim_bench.model.velocity_law`)
for ``friction="velocity"``.

Free parameters: any :class:`~sim_bench.params.ModelParams` field, ``force_scale`` (a
factor on every trial's delivered force) and, for the velocity law, its coefficients
``friction_gain`` [N/(m/s)^b], ``friction_exponent`` [1] and ``friction_offset`` [N]; a
coefficient that is not free follows μ, the paper's law scaled to P_f at 0.01 m/s. The
solver works on each parameter divided by its starting magnitude, within physical bounds.

The uncertainty is the larger, per parameter, of the model-based covariance (JᵀJ)⁻¹
scaled by χ²/dof when that exceeds 1, and the cluster-robust (sandwich) covariance with
the trials as clusters, which holds when a trial's frames are correlated or the trials
scatter; intervals use Student's t with (trials − 1) degrees of freedom. A parameter
whose relative uncertainty exceeds :data:`UNIDENTIFIABLE_RELATIVE` or that lies along a
direction the data do not constrain (singular value below :data:`SINGULAR_RTOL` of the
largest) is reported as not identifiable.
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.optimize import least_squares
from scipy.stats import qmc

from calibration.quantities import QUANTITIES
from rig.identification.data import TrialHistory
from sim_bench.model.velocity_law import STEP_S, VelocityLaw, velocity_law_positions
from sim_bench.model.window import capsule_positions
from sim_bench.params import Excitation, ModelParams

FRICTION_LAWS = ("coulomb", "velocity")
LAW_COEFFICIENTS = {"friction_gain": "N/(m/s)^b", "friction_exponent": "1", "friction_offset": "N"}
UNITS = {**{name: QUANTITIES[name].unit for name in ModelParams.model_fields}, "force_scale": "1", **LAW_COEFFICIENTS}
"""Every name ``--free`` accepts and its SI unit."""

TYPICAL = {"gap1": 1e-3, "gap2": 1e-3, "c": 0.01, "mu": 0.2}
"""Scale of a parameter whose starting value is 0 [SI]."""
UPPER = {"friction_exponent": 2.0, "mu": 10.0}
UNIDENTIFIABLE_RELATIVE = 0.5
SINGULAR_RTOL = 1e-6
DIFF_STEP = 1e-4
START_SPREAD = 1.5
"""Search box: each free parameter between start / 1.5 and start × 1.5."""


class IdentificationError(ValueError):
    """A request identification cannot do; the message names the field, the value and what is allowed."""


def check_free(names: list[str], friction: str) -> None:
    """Refuse an unknown, repeated or law-inapplicable free parameter, or an unknown law."""
    if friction not in FRICTION_LAWS:
        raise IdentificationError(f"--friction: {friction!r} is not a friction law; allowed: {', '.join(FRICTION_LAWS)}")
    if not names:
        raise IdentificationError("--free: no parameter named; allowed: " + ", ".join(UNITS))
    for name in names:
        if name not in UNITS:
            raise IdentificationError(f"--free: {name!r} is not a parameter; allowed: {', '.join(UNITS)}")
        if name in LAW_COEFFICIENTS and friction != "velocity":
            raise IdentificationError(f"--free: {name!r} is a coefficient of the velocity law, not of {friction!r} "
                                      "friction; allowed with --friction velocity")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise IdentificationError(f"--free: {', '.join(repeated)} named more than once")


@dataclass(frozen=True)
class Problem:
    """Trials, the parameters in force, which of them are free and the friction law."""

    trials: tuple[TrialHistory, ...]
    base: ModelParams
    free: tuple[str, ...]
    friction: str = "coulomb"
    force_scale: float = 1.0
    step: float = STEP_S

    def __post_init__(self):
        check_free(list(self.free), self.friction)
        if not self.trials:
            raise IdentificationError("no comparable trial to fit (status ok, with a velocity, a period and a window)")

    def start_values(self) -> np.ndarray:
        """The free parameters' values in force [SI]."""
        law = VelocityLaw.scaled_to(self.base)
        coefficients = {"friction_gain": law.gain, "friction_exponent": law.exponent, "friction_offset": law.offset}
        known = {**self.base.model_dump(), "force_scale": self.force_scale, **coefficients}
        return np.array([known[name] for name in self.free], dtype=float)

    def scales(self) -> np.ndarray:
        """The magnitude each free parameter is divided by in the solver [SI]."""
        return np.array([abs(v) if v != 0 else TYPICAL.get(n, 1.0) for n, v in zip(self.free, self.start_values())])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the scaled parameters."""
        low, high = [], []
        for name, scale in zip(self.free, self.scales()):
            quantity = QUANTITIES.get(name)
            lower = quantity.range.low if quantity is not None else 0.0
            open_low = quantity.range.low_open if quantity is not None else name != "friction_offset"
            low.append(max(lower, 0.0) / scale + (1e-3 if open_low else 0.0))
            high.append(UPPER.get(name, 10.0 * scale) / scale)
        return np.array(low), np.array(high)

    def with_trials(self, trials) -> "Problem":
        """The same problem over other trials."""
        return Problem(tuple(trials), self.base, self.free, self.friction, self.force_scale, self.step)

    def model(self, values: np.ndarray) -> tuple[ModelParams, float, VelocityLaw | None]:
        """Parameters, force scale and velocity law (None for Coulomb) at free ``values`` [SI]."""
        named = dict(zip(self.free, (float(v) for v in values)))
        fields = {n: v for n, v in named.items() if n in ModelParams.model_fields}
        params = self.base.model_copy(update=fields)
        if self.friction == "coulomb":
            return params, named.get("force_scale", self.force_scale), None
        tied = VelocityLaw.scaled_to(params)
        law = VelocityLaw(named.get("friction_gain", tied.gain), named.get("friction_exponent", tied.exponent),
                          named.get("friction_offset", tied.offset))
        return params, named.get("force_scale", self.force_scale), law

    def positions(self, values: np.ndarray, trial: TrialHistory, times: np.ndarray) -> np.ndarray:
        """The model's X_c [m] of ``trial`` at ``times`` [s] with free ``values`` [SI]."""
        params, scale, law = self.model(values)
        e = trial.excitation
        excitation = Excitation(period=e.period, duty=e.duty, force=e.force * scale, time_constant=e.time_constant)
        if law is None:
            return capsule_positions(params, excitation, times)
        return velocity_law_positions(params, excitation, law, times, self.step)

    def window_velocity(self, values: np.ndarray, trial: TrialHistory) -> float:
        """The model's V_avg [m/s] over ``trial``'s window."""
        x0, x1 = self.positions(values, trial, np.array(trial.window))
        return float((x1 - x0) / (trial.window[1] - trial.window[0]))

    def trial_residuals(self, values: np.ndarray, trial: TrialHistory) -> np.ndarray:
        """Weighted residuals of one trial (frames, or its V_avg when it has no frames)."""
        if not trial.has_history:
            sigma = trial.velocity_sigma if trial.velocity_sigma > 0 else 1e-4
            return np.array([(trial.velocity - self.window_velocity(values, trial)) / sigma])
        weights = 1.0 / trial.sigma
        difference = trial.x - self.positions(values, trial, trial.times)
        offset = np.sum(difference * weights**2) / np.sum(weights**2)
        return (difference - offset) * weights

    def residuals(self, scaled: np.ndarray) -> np.ndarray:
        """Every trial's weighted residuals at scaled free parameters."""
        values = scaled * self.scales()
        try:
            return np.concatenate([self.trial_residuals(values, t) for t in self.trials])
        except (RuntimeError, ValueError):
            return np.full(self.size, 1e6)

    @property
    def size(self) -> int:
        """Number of residuals."""
        return sum(t.times.size if t.has_history else 1 for t in self.trials)

    @property
    def dof(self) -> int:
        """Residuals less the free parameters and the profiled offsets."""
        return self.size - len(self.free) - sum(t.has_history for t in self.trials)


@dataclass(frozen=True)
class LocalFit:
    """One least-squares run from one start (scaled parameters)."""

    start: np.ndarray
    scaled: np.ndarray
    cost: float
    success: bool
    evaluations: int
    message: str


def fit_from(problem: Problem, start: np.ndarray, max_evaluations: int = 200) -> LocalFit:
    """``least_squares`` (trust region reflective, bounded) from scaled ``start`` (runs in a worker)."""
    low, high = problem.bounds()
    start = np.clip(start, low + 1e-9, high - 1e-9)
    result = least_squares(problem.residuals, start, bounds=(low, high), diff_step=DIFF_STEP, x_scale=1.0,
                           max_nfev=max_evaluations, xtol=1e-8, ftol=1e-10)
    return LocalFit(start, result.x, float(2 * result.cost), bool(result.status > 0), int(result.nfev), str(result.message))


def _costs(problem: Problem, points: np.ndarray) -> np.ndarray:
    """χ² at each row of scaled ``points`` (runs in a worker)."""
    return np.array([float(np.sum(problem.residuals(p) ** 2)) for p in points])


def global_search(problem: Problem, executor: Executor, points: int, rounds: int, seed: int, spread: float = START_SPREAD,
                  centre: np.ndarray | None = None, keep: int = 4) -> np.ndarray:
    """The ``keep`` best of ``rounds`` rounds of ``points`` Sobol points (scaled parameters).

    The first round fills the box centre / spread .. centre × spread (centre: the start in
    force); each next round a box a third as wide around the best point so far. The cost
    jumps where an orbit changes (grazing, period doubling), so the search samples it
    rather than following its gradient.
    """
    low, high = problem.bounds()
    centre = np.ones(len(problem.free)) if centre is None else centre
    half = np.full(len(problem.free), np.log(spread))
    sobol = qmc.Sobol(len(problem.free), scramble=True, seed=seed)
    tried, costs = [centre[None, :]], [_costs(problem, centre[None, :])]
    for _ in range(rounds):
        unit = sobol.random(points)
        candidates = np.clip(centre * np.exp((2 * unit - 1) * half), low + 1e-6, high - 1e-6)
        chunks = np.array_split(candidates, max(1, min(points, 4 * _workers(executor))))
        tried.append(candidates)
        costs.append(np.concatenate([f.result() for f in [executor.submit(_costs, problem, c) for c in chunks]]))
        every, cost = np.vstack(tried), np.concatenate(costs)
        centre = every[np.argmin(cost)]
        half = half / 3.0
    every, cost = np.vstack(tried), np.concatenate(costs)
    return every[np.argsort(cost)[:keep]]


def _workers(executor: Executor) -> int:
    """How many tasks ``executor`` runs at once (1 when it does not say)."""
    return int(getattr(executor, "_max_workers", 1) or 1)


def polish(problem: Problem, executor: Executor, points: np.ndarray, max_evaluations: int = 200) -> list[LocalFit]:
    """One :func:`fit_from` per start, submitted to ``executor``."""
    futures = [executor.submit(fit_from, problem, p, max_evaluations) for p in points]
    return [f.result() for f in futures]


@dataclass(frozen=True)
class Estimate:
    """The best fit with its uncertainty (SI); ``identifiable`` False where the data do not tell."""

    problem: Problem
    values: np.ndarray
    covariance: np.ndarray
    identifiable: dict[str, bool]
    reasons: dict[str, str]
    chi2: float
    rms: float
    converged: bool
    starts_agreeing: int
    fits: list[LocalFit]

    @property
    def sigma(self) -> np.ndarray:
        """Standard uncertainties [SI]."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    def interval95(self) -> np.ndarray:
        """Half-width of the 95 % interval [SI], Student's t with trials − 1 degrees of freedom."""
        dof = max(len(self.problem.trials) - 1, 1)
        return float(stats.t.ppf(0.975, dof)) * self.sigma

    def correlation(self) -> np.ndarray:
        """Correlation matrix of the free parameters."""
        sigma = self.sigma
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.covariance / np.outer(sigma, sigma)


def _jacobian(problem: Problem, scaled: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of the weighted residuals in scaled parameters."""
    low, high = problem.bounds()
    columns = []
    for i in range(scaled.size):
        h = DIFF_STEP * max(abs(scaled[i]), 1.0)
        up, down = scaled.copy(), scaled.copy()
        up[i] = min(scaled[i] + h, high[i])
        down[i] = max(scaled[i] - h, low[i])
        columns.append((problem.residuals(up) - problem.residuals(down)) / (up[i] - down[i]))
    return np.column_stack(columns)


def covariance_at(problem: Problem, scaled: np.ndarray) -> tuple[np.ndarray, dict[str, bool], dict[str, str]]:
    """Covariance of the scaled parameters (larger of model-based and cluster-robust per
    parameter, the correlations of the cluster-robust one) and which parameters are identifiable."""
    jac = _jacobian(problem, scaled)
    r = problem.residuals(scaled)
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    keep = s > SINGULAR_RTOL * (s[0] if s.size else 1.0)
    inverse_s2 = np.where(keep, 1.0 / np.where(keep, s, 1.0) ** 2, 0.0)
    bread = (vt.T * inverse_s2) @ vt
    model_based = bread * max(1.0, float(r @ r) / max(problem.dof, 1))
    bounds = np.cumsum([0] + [t.times.size if t.has_history else 1 for t in problem.trials])
    scores = np.array([jac[a:b].T @ r[a:b] for a, b in zip(bounds[:-1], bounds[1:])])
    clusters = len(problem.trials)
    robust = bread @ (scores.T @ scores) @ bread * (clusters / max(clusters - 1, 1))
    variance = np.maximum(np.diag(model_based), np.diag(robust))
    robust_sd = np.sqrt(np.maximum(np.diag(robust), 1e-300))
    correlation = np.clip(robust / np.outer(robust_sd, robust_sd), -1.0, 1.0)
    np.fill_diagonal(correlation, 1.0)
    sd = np.sqrt(variance)
    covariance = correlation * np.outer(sd, sd)
    identifiable, reasons = {}, {}
    null = vt[~keep]
    for i, name in enumerate(problem.free):
        relative = sd[i] / max(abs(scaled[i]), 1e-12)
        if null.size and np.max(np.abs(null[:, i])) > 0.1:
            partners = [problem.free[j] for j in range(len(problem.free)) if j != i and np.max(np.abs(null[:, j])) > 0.1]
            with_whom = f" separately from {', '.join(partners)}" if partners else ""
            identifiable[name], reasons[name] = False, f"the data do not constrain {name}{with_whom} (singular direction)"
        elif not relative <= UNIDENTIFIABLE_RELATIVE:
            identifiable[name], reasons[name] = False, (f"relative uncertainty {relative:.0%} exceeds "
                                                        f"{UNIDENTIFIABLE_RELATIVE:.0%}")
        else:
            identifiable[name] = True
    return covariance, identifiable, reasons


def identify_parameters(problem: Problem, executor: Executor, points: int = 32, rounds: int = 5, keep: int = 4,
                        seed: int = 0, centre: np.ndarray | None = None, spread: float = START_SPREAD) -> Estimate:
    """Global search, least squares from its ``keep`` best points, the covariance at the best fit."""
    fits = polish(problem, executor, global_search(problem, executor, points, rounds, seed, spread, centre, keep))
    best = min(fits, key=lambda f: f.cost)
    agreeing = sum(f.cost <= best.cost * (1 + 1e-3) + 1e-9 for f in fits)
    scaled_covariance, identifiable, reasons = covariance_at(problem, best.scaled)
    scales = problem.scales()
    r = problem.residuals(best.scaled)
    raw = r * np.concatenate([t.sigma if t.has_history else [t.velocity_sigma or 1e-4] for t in problem.trials])
    history = np.concatenate([np.full(t.times.size, True) if t.has_history else [False] for t in problem.trials])
    rms = float(np.sqrt(np.mean(raw[history] ** 2))) if history.any() else math.nan
    return Estimate(
        problem=problem,
        values=best.scaled * scales,
        covariance=scaled_covariance * np.outer(scales, scales),
        identifiable=identifiable,
        reasons=reasons,
        chi2=float(r @ r),
        rms=rms,
        converged=best.success,
        starts_agreeing=int(agreeing),
        fits=fits,
    )

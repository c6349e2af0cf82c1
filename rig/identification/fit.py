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

A free parameter named ``per_trial`` takes its own value in every trial (the intestine's
friction differs wherever the capsule is put down): the solver fits one value per trial
(after the search with one value for all trials, the shared values are searched again
with each trial's own values searched alone at every point; the Jacobian's columns of
different trials share one evaluation), and the parameter
reported is their mean over the trials, with the trial-to-trial standard deviation as its
``spread``; a setting no trial was fitted at is predicted with the mean.

The uncertainty is the larger, per parameter, of the model-based covariance (JᵀJ)⁻¹
scaled by χ²/dof when that exceeds 1, and the cluster-robust (sandwich) covariance with
the trials as clusters, which holds when a trial's frames are correlated or the trials
scatter; for a per-trial parameter also the spread of its trial values over √trials
(they scatter by more than each is uncertain). Intervals use Student's t with
(trials − 1) degrees of freedom. A parameter whose relative uncertainty exceeds
:data:`UNIDENTIFIABLE_RELATIVE` or that lies along a direction the data do not constrain
(singular value below :data:`SINGULAR_RTOL` of the largest) is reported as not
identifiable. A fixed parameter with a stated uncertainty adds its linearised effect
(:func:`fixed_parameter_shifts`).

Predictability: a trial's model history is used only as far as the model's response to
the free parameters stays linear over ±:data:`LINEARITY` of each parameter's scale (ten
times the Jacobian's difference step, so that the Jacobian describes the model beyond the
step it was taken over): its frames
up to the first at which the second difference x(θ + h) − 2 x(θ) + x(θ − h) along any
free parameter exceeds :data:`HORIZON` of the frame's σ (a V_avg-only trial while its
V_avg's does). On a regular orbit the history moves smoothly with the parameters; on a
chaotic orbit or a long transient between coexisting orbits (the period-3 orbit at
T = 25 ms, D = 0.8 of a 20 % stiffer spring) any difference in the model, numerical or
physical, grows until the history no longer tells the parameters but the difference's
detail: such a trial's exact model and the twin's 5 µs integration part by up to 47 µm
(with 1 µs steps still 31 µm), and fitted whole it gave a k 16 of its σ off. The horizon
depends on the parameters, so the search with one value for all trials runs within the
horizon at the start, and from that search's best on every horizon keeps the shorter of
it and those before it (:func:`identify_parameters`): a fit that compared points on
frames chaotic at some of them would prefer those where the frames are regular.

Multistart: the search keeps the best point of each of several basins
(:func:`global_search`), and those points, then the least-squares fits from them, are
compared by χ² over the residuals every one of them predicts (:func:`common_costs`), not
each within its own horizon: a point whose horizon is shorter leaves out the frames it
predicts worst, and its χ² over fewer residuals would make it look the better fit. The
chosen point's own horizon then serves the fit.
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass, replace

import numpy as np
from scipy import sparse, stats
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
SEARCH_STEP = 2e-5
"""Integration step [s] of the velocity-law model in the search, the bootstrap and the folds
(a tenth of the cost at 5 µs; histories within 11 µm of the 5 µs ones); the fit is finished
and its uncertainty taken at the problem's own step."""
PER_TRIAL_SPREAD = 1.1
"""Search box of a per-trial value round the common one: ×/÷ 1.1, three times a 3 % trial-to-trial spread."""
PROFILE_SPREAD = 1.2
"""Box of the shared parameters' search with per-trial ones: ×/÷ 1.2 round the search with one value for all
trials, whose k lies up to 14 % off (3 % trial-to-trial friction fitted with one μ)."""
LINEARITY = 1e-3
"""Relative step of each free parameter over which a trial's predicted history must stay linear."""
HORIZON = 0.25
"""A frame is predictable while its second difference over ±LINEARITY stays within this fraction of its σ."""
HORIZON_PASSES = 3
FINISH_EVALUATIONS = 8
"""Evaluations of the fit's finishing at the problem's own step from its optimum at
:data:`SEARCH_STEP` (the two steps' histories differ by a fraction of σ, so a few
Gauss–Newton steps finish it)."""
XTOL = 1e-6
"""Relative step of the scaled parameters at which a least-squares fit stops: a twentieth of
the smallest relative uncertainty met (μ to 2e-5 from 44 trials without scatter)."""
FTOL = 1e-6
"""Relative change of χ² at which a least-squares fit stops: 0.004 at χ² = 4000, a parameter
shift of a twentieth of its uncertainty."""


class IdentificationError(ValueError):
    """A request identification cannot do; the message names the field, the value and what is allowed."""


def check_free(names: list[str], friction: str, per_trial: list[str] = ()) -> None:
    """Refuse an unknown, repeated or law-inapplicable free parameter, an unknown law, or a
    per-trial parameter that is not free."""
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
    for option, given in (("--free", names), ("--per-trial", list(per_trial))):
        repeated = sorted({n for n in given if given.count(n) > 1})
        if repeated:
            raise IdentificationError(f"{option}: {', '.join(repeated)} named more than once")
    for name in per_trial:
        if name not in names:
            raise IdentificationError(f"--per-trial: {name!r} is not free; allowed: one of --free ({', '.join(names)})")


@dataclass(frozen=True)
class Problem:
    """Trials, the parameters in force, which of them are free (and which of those per
    trial) and the friction law.

    The solver's vector holds the shared free parameters, then each trial's per-trial
    ones (trial by trial), each divided by its scale; one value per free parameter (the
    same in every trial) is accepted wherever a solver vector is.
    """

    trials: tuple[TrialHistory, ...]
    base: ModelParams
    free: tuple[str, ...]
    friction: str = "coulomb"
    force_scale: float = 1.0
    step: float = STEP_S
    per_trial: tuple[str, ...] = ()

    def __post_init__(self):
        check_free(list(self.free), self.friction, list(self.per_trial))
        if not self.trials:
            raise IdentificationError("no comparable trial to fit (status ok, with a velocity, a period and a window)")

    @property
    def shared(self) -> tuple[str, ...]:
        """The free parameters one value serves every trial of."""
        return tuple(n for n in self.free if n not in self.per_trial)

    @property
    def width(self) -> int:
        """Length of the solver's vector."""
        return len(self.shared) + len(self.trials) * len(self.per_trial)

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
        """Lower and upper bounds of the scaled free parameters."""
        low, high = [], []
        for name, scale in zip(self.free, self.scales()):
            quantity = QUANTITIES.get(name)
            lower = quantity.range.low if quantity is not None else 0.0
            open_low = quantity.range.low_open if quantity is not None else name != "friction_offset"
            low.append(max(lower, 0.0) / scale + (1e-3 if open_low else 0.0))
            high.append(UPPER.get(name, 10.0 * scale) / scale)
        return np.array(low), np.array(high)

    def _indices(self) -> tuple[list[int], list[int]]:
        return ([self.free.index(n) for n in self.shared], [self.free.index(n) for n in self.per_trial])

    def solver(self, scaled: np.ndarray) -> np.ndarray:
        """The solver's vector of ``scaled``: as it is, or one value per free parameter spread to every trial."""
        scaled = np.asarray(scaled, dtype=float)
        if scaled.size != len(self.free):
            return scaled
        shared, own = self._indices()
        return np.concatenate([scaled[shared], np.tile(scaled[own], len(self.trials))])

    def reduction(self) -> np.ndarray:
        """The matrix taking the solver's vector to one value per free parameter (per-trial: the trials' mean)."""
        shared, own = self._indices()
        out = np.zeros((len(self.free), self.width))
        for column, row in enumerate(shared):
            out[row, column] = 1.0
        for j, row in enumerate(own):
            out[row, len(shared) + j::len(own)] = 1.0 / len(self.trials)
        return out

    def reduce(self, scaled: np.ndarray) -> np.ndarray:
        """One scaled value per free parameter (per-trial: the mean over the trials)."""
        return self.reduction() @ self.solver(scaled)

    def trial_vectors(self, scaled: np.ndarray) -> np.ndarray:
        """Per trial (rows) the scaled value of every free parameter in it."""
        full = self.solver(scaled)
        shared, own = self._indices()
        rows = np.empty((len(self.trials), len(self.free)))
        rows[:, shared] = full[:len(shared)]
        if own:
            rows[:, own] = full[len(shared):].reshape(len(self.trials), len(own))
        return rows

    def carry(self, scaled: np.ndarray, source: "Problem") -> np.ndarray:
        """This problem's solver vector from ``source``'s: the shared values, each trial's own
        values where ``source`` has the trial, else ``source``'s mean."""
        rows = source.trial_vectors(scaled)
        mean = source.reduce(scaled)
        known = {(t.campaign, t.trial): row for t, row in zip(source.trials, rows)}
        shared, own = self._indices()
        own_values = [known.get((t.campaign, t.trial), mean)[own] for t in self.trials]
        return np.concatenate([mean[shared], *own_values]) if own else mean[shared]

    def solver_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the solver's vector."""
        low, high = self.bounds()
        return self.solver(low), self.solver(high)

    def sparsity(self):
        """Which residuals each solver variable moves (None without per-trial parameters)."""
        if not self.per_trial:
            return None
        pattern = sparse.lil_matrix((self.size, self.width), dtype=int)
        pattern[:, :len(self.shared)] = 1
        q, start = len(self.per_trial), 0
        for i, size in enumerate(self.residual_counts()):
            first = len(self.shared) + i * q
            pattern[start:start + size, first:first + q] = 1
            start += size
        return pattern

    def with_trials(self, trials) -> "Problem":
        """The same problem over other trials."""
        return replace(self, trials=tuple(trials))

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
        """Every trial's weighted residuals at the scaled solver vector (or one value per free parameter)."""
        rows = self.trial_vectors(scaled) * self.scales()
        try:
            return np.concatenate([self.trial_residuals(row, t) for row, t in zip(rows, self.trials)])
        except (RuntimeError, ValueError):
            return np.full(self.size, 1e6)

    def residual_counts(self) -> list[int]:
        """Residuals of each trial."""
        return [t.times.size if t.has_history else 1 for t in self.trials]

    @property
    def size(self) -> int:
        """Number of residuals."""
        return sum(self.residual_counts())

    @property
    def dof(self) -> int:
        """Residuals less the solver's variables and the profiled offsets."""
        return self.size - self.width - sum(t.has_history for t in self.trials)


def searching(problem: Problem) -> Problem:
    """``problem`` as the search, the bootstrap and the folds run it: the velocity law's
    model at :data:`SEARCH_STEP` when that is coarser than the problem's step."""
    if problem.friction != "velocity" or problem.step >= SEARCH_STEP:
        return problem
    return replace(problem, step=SEARCH_STEP)


@dataclass(frozen=True)
class Horizon:
    """How much of one trial the model predicts reproducibly: of its ``residuals`` (frames,
    or 1 for a V_avg) the leading ``kept``, and the time [s] of the first beyond (None when
    every one is kept)."""

    campaign: str
    trial: int
    residuals: int
    kept: int
    time: float | None

    @property
    def left_out(self) -> bool:
        """True when too little of the trial is predictable to fit (fewer than three frames, or its V_avg)."""
        return self.kept == 0 or (self.residuals > 1 and self.kept < 3)

    def to_json(self) -> dict:
        return {"campaign": self.campaign, "trial": self.trial, "residuals": self.residuals, "kept": self.kept,
                "beyond_s": self.time, "left_out": self.left_out}


def _second_difference(problem: Problem, values: np.ndarray, predict) -> np.ndarray:
    """Largest |f(θ + h) − 2 f(θ) + f(θ − h)| over the free parameters, h = LINEARITY × scale
    (less where a bound is nearer), of ``predict(values)`` [SI]."""
    low, high = problem.bounds()
    scales = problem.scales()
    centre = predict(values)
    worst = np.zeros_like(centre)
    for i, scale in enumerate(scales):
        h = min(LINEARITY * scale, values[i] - low[i] * scale, high[i] * scale - values[i])
        if not h > 0:
            continue
        up, down = values.copy(), values.copy()
        up[i] += h
        down[i] -= h
        worst = np.maximum(worst, np.abs(predict(up) - 2 * centre + predict(down)))
    return worst


def trial_horizon(problem: Problem, values: np.ndarray, trial: TrialHistory) -> Horizon:
    """``trial``'s :class:`Horizon` with free ``values`` [SI]."""
    if not trial.has_history:
        sigma = trial.velocity_sigma if trial.velocity_sigma > 0 else 1e-4
        bent = _second_difference(problem, values, lambda v: np.array([problem.window_velocity(v, trial)]))[0]
        agree = bent <= HORIZON * sigma
        return Horizon(trial.campaign, trial.trial, 1, int(agree), None if agree else float(trial.window[1]))
    bent = _second_difference(problem, values, lambda v: problem.positions(v, trial, trial.times))
    beyond = np.flatnonzero(bent > HORIZON * trial.sigma)
    kept = int(beyond[0]) if beyond.size else trial.times.size
    return Horizon(trial.campaign, trial.trial, trial.times.size, kept,
                   float(trial.times[kept]) if beyond.size else None)


def _horizons(problem: Problem, pairs: list[tuple[np.ndarray, TrialHistory]]) -> list[Horizon]:
    """:func:`trial_horizon` of each (values [SI], trial) pair (runs in a worker)."""
    out = []
    for values, trial in pairs:
        try:
            out.append(trial_horizon(problem, values, trial))
        except (RuntimeError, ValueError):
            out.append(Horizon(trial.campaign, trial.trial, trial.times.size if trial.has_history else 1, 0, 0.0))
    return out


def horizons(problem: Problem, scaled: np.ndarray, executor: Executor) -> tuple[Horizon, ...]:
    """Every trial's :class:`Horizon` at ``scaled``, the trials shared among ``executor``'s
    workers (the velocity law's model at the search's step: the horizon asks how the
    history bends, which the coarser step tells as well)."""
    rows = problem.trial_vectors(scaled) * problem.scales()
    rough = searching(problem)
    parts = np.array_split(np.arange(len(problem.trials)), min(len(problem.trials), 2 * _workers(executor)))
    futures = [executor.submit(_horizons, rough, [(rows[i], problem.trials[i]) for i in part]) for part in parts]
    return tuple(h for f in futures for h in f.result())


def within(problem: Problem, found: tuple[Horizon, ...]) -> Problem:
    """``problem`` over its trials cut at their horizons ``found``: a history's frames up to
    its first unpredictable one (left out below three), a V_avg only when predictable."""
    kept = []
    for trial, horizon in zip(problem.trials, found):
        if horizon.left_out:
            continue
        n = horizon.kept
        kept.append(replace(trial, times=trial.times[:n], x=trial.x[:n], sigma=trial.sigma[:n]) if trial.has_history else trial)
    if not kept:
        raise IdentificationError(f"no trial the model predicts smoothly: in every one of the {len(problem.trials)} "
                                  f"the history bends beyond its uncertainty over a {LINEARITY:.0%} change of a free parameter")
    return problem.with_trials(kept)


def shared_horizons(*found: tuple[Horizon, ...]) -> tuple[Horizon, ...]:
    """Per trial the shortest of several fits' horizons (the data every one of them predicts)."""
    return tuple(min(group, key=lambda h: h.kept) for group in zip(*found))


@dataclass(frozen=True)
class LocalFit:
    """One least-squares run from one start (scaled solver vectors)."""

    start: np.ndarray
    scaled: np.ndarray
    cost: float
    success: bool
    evaluations: int
    message: str


def fit_from(problem: Problem, start: np.ndarray, max_evaluations: int = 200, executor: Executor | None = None) -> LocalFit:
    """``least_squares`` (trust region reflective, bounded) from scaled ``start`` (runs in a
    worker; given an ``executor``, in the caller with every evaluation's trials shared among
    its workers)."""
    low, high = problem.solver_bounds()
    start = np.clip(problem.solver(start), low + 1e-9, high - 1e-9)
    pattern = problem.sparsity()
    function = problem.residuals if executor is None or _workers(executor) < 2 else _SharedResiduals(problem, executor)
    result = least_squares(function, start, bounds=(low, high), diff_step=DIFF_STEP, x_scale=1.0,
                           max_nfev=max_evaluations, xtol=XTOL, ftol=FTOL,
                           **({} if pattern is None else {"jac_sparsity": pattern}))
    return LocalFit(start, result.x, float(2 * result.cost), bool(result.status > 0), int(result.nfev), str(result.message))


class _SharedResiduals:
    """``problem.residuals`` with the trials dealt among ``executor``'s workers."""

    def __init__(self, problem: Problem, executor: Executor):
        self.problem, self.executor = problem, executor
        self.parts = np.array_split(np.arange(len(problem.trials)), min(len(problem.trials), _workers(executor)))
        self.problems = [problem.with_trials([problem.trials[i] for i in part]) for part in self.parts]

    def __call__(self, scaled: np.ndarray) -> np.ndarray:
        scaled = self.problem.solver(scaled)
        shared, q = len(self.problem.shared), len(self.problem.per_trial)
        own = scaled[shared:].reshape(len(self.problem.trials), q)
        futures = [self.executor.submit(_residuals, p, np.concatenate([scaled[:shared], own[part].ravel()]))
                   for p, part in zip(self.problems, self.parts)]
        return np.concatenate([f.result() for f in futures])


def _residuals(problem: Problem, scaled: np.ndarray) -> np.ndarray:
    """``problem.residuals(scaled)`` (runs in a worker)."""
    return problem.residuals(scaled)


def _costs(problem: Problem, points: np.ndarray) -> np.ndarray:
    """χ² at each row of scaled ``points`` (runs in a worker)."""
    return np.array([float(np.sum(problem.residuals(p) ** 2)) for p in points])


def global_search(problem: Problem, executor: Executor, points: int, rounds: int, seed: int, spread: float = START_SPREAD,
                  centre: np.ndarray | None = None, keep: int = 3) -> np.ndarray:
    """The best point of each of up to ``keep`` basins, best first, after ``rounds`` rounds
    of Sobol points (one scaled value per free parameter, the same in every trial).

    The first round fills the box centre / spread .. centre × spread (centre: the start in
    force) with ``points`` points. Its best points that lie outside one another's next box
    (:func:`_branches`) each start a branch; each next round samples ``points`` / branches
    points in a box a third as wide around its branch's best so far. The cost jumps where
    an orbit changes (grazing, period doubling), so the search samples it rather than
    following its gradient; narrowing round one best point alone locks onto whichever
    basin the first round happened to sample best, and a basin beside it that the first
    round sampled worse is lost.
    """
    low, high = problem.bounds()
    centre = np.ones(len(problem.free)) if centre is None else centre
    half = np.full(len(problem.free), np.log(spread))
    sobol = qmc.Sobol(len(problem.free), scramble=True, seed=seed)
    first = np.vstack([centre[None, :], np.clip(centre * np.exp((2 * sobol.random(points) - 1) * half), low + 1e-6, high - 1e-6)])
    cost = _spread_costs(problem, executor, first)
    branches = [(first[i], cost[i]) for i in _branches(first, cost, half / 3.0, keep)]
    per_branch = max(4, points // max(len(branches), 1))
    for _ in range(rounds - 1):
        half = half / 3.0
        candidates = [np.clip(best * np.exp((2 * sobol.random(per_branch) - 1) * half), low + 1e-6, high - 1e-6)
                      for best, _ in branches]
        cost = _spread_costs(problem, executor, np.vstack(candidates)).reshape(len(branches), per_branch)
        branches = [(c[np.argmin(k)], k.min()) if k.min() < lowest else (best, lowest)
                    for (best, lowest), c, k in zip(branches, candidates, cost)]
    return np.array([best for best, _ in sorted(branches, key=lambda pair: pair[1])])


def _branches(tried: np.ndarray, cost: np.ndarray, half: np.ndarray, count: int) -> list[int]:
    """Indices of up to ``count`` of the lowest-cost rows of ``tried`` (scaled), each outside
    the box of log half-width ``half`` round every one chosen before it."""
    chosen: list[int] = []
    for i in np.argsort(cost):
        if len(chosen) == count or not np.isfinite(cost[i]):
            break
        if all(np.any(np.abs(np.log(tried[i] / tried[j])) > half) for j in chosen):
            chosen.append(int(i))
    return chosen


def _spread_costs(problem: Problem, executor: Executor, points: np.ndarray) -> np.ndarray:
    """χ² at each row of scaled ``points``, the rows shared among ``executor``'s workers."""
    chunks = np.array_split(points, max(1, min(len(points), 4 * _workers(executor))))
    return np.concatenate([f.result() for f in [executor.submit(_costs, problem, c) for c in chunks]])


def per_trial_search(problem: Problem, reduced: np.ndarray, seed: int, points: int = 8, rounds: int = 3,
                     spread: float = PER_TRIAL_SPREAD) -> tuple[np.ndarray, float]:
    """The solver vector with the shared values of ``reduced`` (scaled, one per free
    parameter) and each trial's per-trial values searched alone, and its χ²: ``rounds``
    rounds of ``points`` Sobol points in a box from value / spread to value × spread round
    the common value, a third as wide each round round the trial's best so far (runs in a
    worker)."""
    own = [problem.free.index(n) for n in problem.per_trial]
    low, high = (bound[own] for bound in problem.bounds())
    sobol = qmc.Sobol(len(own), scramble=True, seed=seed)
    units = [sobol.random(points) for _ in range(rounds)]
    chosen, total = [], 0.0
    for trial in problem.trials:
        alone = problem.with_trials([trial])
        values = reduced.copy()

        def cost(candidate: np.ndarray) -> float:
            values[own] = candidate
            return float(np.sum(alone.residuals(values) ** 2))

        best = reduced[own].copy()
        lowest = cost(best)
        half = np.full(len(own), np.log(spread))
        for unit in units:
            for candidate in np.clip(best * np.exp((2 * unit - 1) * half), low + 1e-6, high - 1e-6):
                value = cost(candidate)
                if value < lowest:
                    best, lowest = candidate.copy(), value
            half = half / 3.0
        chosen.append(best)
        total += lowest
    shared = [problem.free.index(n) for n in problem.shared]
    return np.concatenate([reduced[shared], *chosen]), total


def profiled_search(problem: Problem, executor: Executor, centre: np.ndarray, seed: int, points: int = 16, rounds: int = 2,
                    spread: float = PROFILE_SPREAD, keep: int = 2) -> np.ndarray:
    """The best solver vector of each of up to ``keep`` basins, best first, of a search over
    the shared parameters with every trial's per-trial values searched at each point
    (:func:`per_trial_search`): ``points`` points in the box centre / spread .. centre ×
    spread round ``centre`` (scaled, one per free parameter), then round each basin's best
    (:func:`_branches`) ``points`` / (2 × basins) a round in a box a third as wide. A search
    with one value for all trials finds the shared values biased by the trials' differences."""
    shared = [problem.free.index(n) for n in problem.shared]
    low, high = problem.bounds()
    sobol = qmc.Sobol(max(len(shared), 1), scramble=True, seed=seed)
    half = np.full(len(shared), np.log(spread))

    def around(base: np.ndarray, count: int, width: np.ndarray) -> list[np.ndarray]:
        out = []
        for unit in sobol.random(count):
            point = centre.copy()
            point[shared] = np.clip(base * np.exp((2 * unit - 1) * width), low[shared] + 1e-6, high[shared] - 1e-6)
            out.append(point)
        return out

    def searched(candidates: list[np.ndarray]) -> list[tuple[np.ndarray, float]]:
        return [f.result() for f in [executor.submit(per_trial_search, problem, c, seed) for c in candidates]]

    first = searched([centre] + (around(centre[shared], points, half) if shared and rounds else []))
    if not shared or not rounds:
        return np.array([first[0][0]])
    tried = np.array([vector[:len(shared)] for vector, _ in first])
    branches = [first[i] for i in _branches(tried, np.array([cost for _, cost in first]), half / 3.0, keep)]
    for _ in range(rounds - 1):
        half = half / 3.0
        count = max(2, points // (2 * len(branches)))
        branches = [min([(vector, cost)] + searched(around(vector[:len(shared)], count, half)), key=lambda pair: pair[1])
                    for vector, cost in branches]
    return np.array([vector for vector, _ in sorted(branches, key=lambda pair: pair[1])])


def _workers(executor: Executor) -> int:
    """How many tasks ``executor`` runs at once (1 when it does not say)."""
    return int(getattr(executor, "_max_workers", 1) or 1)


def polish(problem: Problem, executor: Executor, points: np.ndarray, max_evaluations: int = 200) -> list[LocalFit]:
    """One :func:`fit_from` per start, submitted to ``executor``; a single start in the
    caller with its evaluations shared among the workers."""
    if len(points) == 1:
        return [fit_from(problem, points[0], max_evaluations, executor)]
    futures = [executor.submit(fit_from, problem, p, max_evaluations) for p in points]
    return [f.result() for f in futures]


def common_costs(full: Problem, candidates: list[np.ndarray], executor: Executor,
                 before: tuple[Horizon, ...] = ()) -> tuple[np.ndarray, tuple[Horizon, ...]]:
    """χ² of each candidate (solver vectors of ``full``) over the residuals every candidate
    predicts, and those residuals' horizons: per trial the shortest of the candidates'
    horizons and ``before``'s.

    A candidate's own horizon leaves out the frames it predicts worst, so χ² summed within
    each candidate's own horizon favours the candidate that predicts least; over one set of
    residuals the costs are likelihoods of the same data. Without a residual every
    candidate predicts, each is compared by χ² per residual within its own horizon.
    """
    own = [horizons(full, c, executor) for c in candidates]
    common = shared_horizons(*([before] if before else []), *own)
    try:
        problem = within(full, common)
    except IdentificationError:
        alone = [within(full, h) for h in own]
        return np.array([float(_costs(p, p.carry(full.solver(c), full)[None, :])[0]) / p.size
                         for p, c in zip(alone, candidates)]), common
    rows = np.array([problem.carry(c, full) for c in candidates])
    return _spread_costs(problem, executor, rows), common


@dataclass(frozen=True)
class Estimate:
    """The best fit with its uncertainty (SI); ``identifiable`` False where the data do not tell.
    ``problem`` holds the trials of ``full`` cut at their ``horizons`` (one per trial of
    ``full``); ``scaled`` is its solver vector at the fit, ``values`` one value per free
    parameter (per-trial ones: the mean over the trials)."""

    problem: Problem
    scaled: np.ndarray
    values: np.ndarray
    covariance: np.ndarray
    identifiable: dict[str, bool]
    reasons: dict[str, str]
    chi2: float
    rms: float
    converged: bool
    starts_agreeing: int
    fits: list[LocalFit]
    horizons: tuple[Horizon, ...]
    full: Problem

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

    def trial_values(self) -> dict[str, np.ndarray]:
        """Each per-trial parameter's value in every trial of ``problem`` [SI]."""
        rows = self.problem.trial_vectors(self.scaled) * self.problem.scales()
        return {name: rows[:, self.problem.free.index(name)] for name in self.problem.per_trial}

    def spread(self) -> dict[str, float]:
        """Each per-trial parameter's standard deviation over the trials [SI]."""
        return {name: float(np.std(v, ddof=1)) if v.size > 1 else 0.0 for name, v in self.trial_values().items()}


def _jacobian(problem: Problem, scaled: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of the weighted residuals in the solver's scaled variables;
    a per-trial parameter's columns of all trials from one pair of evaluations."""
    scaled = problem.solver(scaled)
    low, high = problem.solver_bounds()
    shared, q = len(problem.shared), len(problem.per_trial)
    groups = [[i] for i in range(shared)] + [list(range(shared + j, problem.width, q)) for j in range(q)]
    owner = np.repeat(np.arange(len(problem.trials)), problem.residual_counts())
    jac = np.zeros((problem.size, problem.width))
    for group in groups:
        up, down = scaled.copy(), scaled.copy()
        for i in group:
            h = DIFF_STEP * max(abs(scaled[i]), 1.0)
            up[i] = min(scaled[i] + h, high[i])
            down[i] = max(scaled[i] - h, low[i])
        change = problem.residuals(up) - problem.residuals(down)
        if len(group) == 1 and group[0] < shared:
            jac[:, group[0]] = change / (up[group[0]] - down[group[0]])
            continue
        for trial, i in enumerate(group):
            rows = owner == trial
            jac[rows, i] = change[rows] / (up[i] - down[i])
    return jac


def covariance_at(problem: Problem, scaled: np.ndarray) -> tuple[np.ndarray, dict[str, bool], dict[str, str]]:
    """Covariance of one scaled value per free parameter (larger of model-based and
    cluster-robust per parameter, for a per-trial one also its trials' spread over
    √trials; the correlations of the cluster-robust one, of the model-based one with
    per-trial parameters) and which parameters are identifiable."""
    scaled = problem.solver(scaled)
    jac = _jacobian(problem, scaled)
    r = problem.residuals(scaled)
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    keep = s > SINGULAR_RTOL * (s[0] if s.size else 1.0)
    inverse_s2 = np.where(keep, 1.0 / np.where(keep, s, 1.0) ** 2, 0.0)
    bread = (vt.T * inverse_s2) @ vt
    bounds = np.cumsum([0] + problem.residual_counts())
    scores = np.array([jac[a:b].T @ r[a:b] for a, b in zip(bounds[:-1], bounds[1:])])
    clusters = len(problem.trials)
    reduction = problem.reduction()
    model_based = reduction @ bread @ reduction.T * max(1.0, float(r @ r) / max(problem.dof, 1))
    robust = reduction @ (bread @ (scores.T @ scores) @ bread) @ reduction.T * (clusters / max(clusters - 1, 1))
    variance = np.maximum(np.diag(model_based), np.diag(robust))
    rows = problem.trial_vectors(scaled)
    for name in problem.per_trial:
        i = problem.free.index(name)
        if clusters > 1:
            variance[i] = max(variance[i], float(np.var(rows[:, i], ddof=1)) / clusters)
    shape = model_based if problem.per_trial else robust
    shape_sd = np.sqrt(np.maximum(np.diag(shape), 1e-300))
    correlation = np.clip(shape / np.outer(shape_sd, shape_sd), -1.0, 1.0)
    np.fill_diagonal(correlation, 1.0)
    sd = np.sqrt(variance)
    covariance = correlation * np.outer(sd, sd)
    identifiable, reasons = {}, {}
    null = np.abs(vt[~keep])
    involved = np.array([null[:, reduction[i] != 0].max(initial=0.0) for i in range(len(problem.free))])
    reduced = reduction @ scaled
    for i, name in enumerate(problem.free):
        relative = sd[i] / max(abs(reduced[i]), 1e-12)
        if involved[i] > 0.1:
            partners = [problem.free[j] for j in range(len(problem.free)) if j != i and involved[j] > 0.1]
            with_whom = f" separately from {', '.join(partners)}" if partners else ""
            identifiable[name], reasons[name] = False, f"the data do not constrain {name}{with_whom} (singular direction)"
        elif not relative <= UNIDENTIFIABLE_RELATIVE:
            identifiable[name], reasons[name] = False, (f"relative uncertainty {relative:.0%} exceeds "
                                                        f"{UNIDENTIFIABLE_RELATIVE:.0%}")
        else:
            identifiable[name] = True
    return covariance, identifiable, reasons


def _fixed_column(problem: Problem, scaled: np.ndarray, name: str, uncertainty: float) -> np.ndarray:
    """Change of the weighted residuals per standard uncertainty [SI] of the fixed parameter
    ``name``: the secant over value ± uncertainty (one-sided where the other side is not
    physical; runs in a worker)."""
    value = getattr(problem.base, name)
    sides = []
    for shift in (uncertainty, -uncertainty):
        try:
            base = ModelParams(**{**problem.base.model_dump(), name: value + shift})
        except ValueError:
            sides.append(None)
            continue
        sides.append(replace(problem, base=base).residuals(scaled))
    up, down = sides
    if up is not None and down is not None:
        return (up - down) / 2.0
    r = problem.residuals(scaled)
    return up - r if up is not None else r - down if down is not None else np.zeros_like(r)


def fixed_parameter_shifts(problem: Problem, scaled: np.ndarray, uncertainties: dict[str, float],
                           executor: Executor) -> dict[str, np.ndarray]:
    """Per fixed parameter with a stated standard uncertainty [SI] the shift of the scaled
    free parameters (one value each) it causes, linearised: −J⁺ (∂r/∂p) u(p), J⁺ the
    Jacobian's pseudo-inverse (type B: the fit holds it at its value in force; each is
    uncorrelated with the others)."""
    names = [n for n in sorted(uncertainties) if n in ModelParams.model_fields and n not in problem.free
             and uncertainties[n] > 0]
    if not names:
        return {}
    scaled = problem.solver(scaled)
    inverse = problem.reduction() @ np.linalg.pinv(_jacobian(problem, scaled), rcond=SINGULAR_RTOL)
    futures = [executor.submit(_fixed_column, problem, scaled, n, float(uncertainties[n])) for n in names]
    return {n: -inverse @ f.result() for n, f in zip(names, futures)}


def identify_parameters(problem: Problem, executor: Executor, points: int = 32, rounds: int = 4, keep: int = 3,
                        seed: int = 0, centre: np.ndarray | None = None, spread: float = START_SPREAD) -> Estimate:
    """Global search over up to ``keep`` basins, least squares from their best points, the
    covariance at the best fit; each trial within its horizon.

    The horizon at the start (``centre``) serves the search with one value for all trials.
    The basins' best points, and after the least squares its fits, are compared on the
    residuals all of them predict (:func:`common_costs`); from the chosen point on, each
    further horizon (at the profiled search's best, at the fit, until it stays, at most
    :data:`HORIZON_PASSES` times) keeps per trial the shorter of it and the horizons before
    it, so that points are compared only on frames every point the fit went through
    predicts. The velocity law is searched and its horizons followed at
    :data:`SEARCH_STEP`, the fit finished at the problem's own step."""
    full = problem
    scales = full.scales()
    coarse = searching(full)
    rough = searching(within(full, horizons(full, np.ones(len(full.free)) if centre is None else centre, executor)))
    starts = global_search(rough, executor, points, rounds, seed, spread, centre, keep)
    if len(starts) > 1:
        starts = starts[np.argsort(common_costs(coarse, list(starts), executor)[0], kind="stable")]
    found = horizons(full, starts[0], executor)
    rough = searching(within(full, found))
    if problem.per_trial:
        starts = profiled_search(rough, executor, starts[0], seed)
        found = shared_horizons(found, horizons(full, full.carry(starts[0], rough), executor))
        previous, rough = rough, searching(within(full, found))
        starts = np.array([rough.carry(start, previous) for start in starts])
    fits = polish(rough, executor, starts)
    if len(fits) > 1:
        costs, _ = common_costs(coarse, [full.carry(f.scaled, rough) for f in fits], executor, found)
    else:
        costs = np.array([fits[0].cost])
    best = fits[int(np.argmin(costs))]
    agreeing = int(np.sum(costs <= costs.min() * (1 + 1e-3) + 1e-9))
    for _ in range(HORIZON_PASSES):
        again = shared_horizons(found, horizons(full, full.carry(best.scaled, rough), executor))
        if [h.kept for h in again] == [h.kept for h in found]:
            break
        following = searching(within(full, again))
        best = polish(following, executor, following.carry(best.scaled, rough)[None, :])[0]
        found, rough = again, following
    problem = within(full, found)
    if rough.step != problem.step:
        best = polish(problem, executor, problem.carry(best.scaled, rough)[None, :], FINISH_EVALUATIONS)[0]
    scaled_covariance, identifiable, reasons = covariance_at(problem, best.scaled)
    r = problem.residuals(best.scaled)
    raw = r * np.concatenate([t.sigma if t.has_history else [t.velocity_sigma or 1e-4] for t in problem.trials])
    history = np.concatenate([np.full(t.times.size, True) if t.has_history else [False] for t in problem.trials])
    rms = float(np.sqrt(np.mean(raw[history] ** 2))) if history.any() else math.nan
    return Estimate(
        problem=problem,
        scaled=best.scaled,
        values=problem.reduce(best.scaled) * scales,
        covariance=scaled_covariance * np.outer(scales, scales),
        identifiable=identifiable,
        reasons=reasons,
        chi2=float(r @ r),
        rms=rms,
        converged=best.success,
        starts_agreeing=int(agreeing),
        fits=fits,
        horizons=found,
        full=full,
    )

"""``capsule-rig identify`` as a function: fit, choose the friction law, check, report.

With one friction law named, that law is fitted. With none, both are: Coulomb first over
the free parameters it has, then the velocity law from the Coulomb values (the paper
found the two dynamics "almost the same") in a box a tenth as wide, over two basins instead
of three; the law with the
lower BIC is reported, with the evidence. The reported law's uncertainty is then checked
by a bootstrap over trials (the larger of the two standard deviations is stated) and its
prediction error measured on held-out settings.
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from rig.identification.fit import (LAW_COEFFICIENTS, UNITS, Estimate, Problem, fixed_parameter_shifts,
                                    identify_parameters, shared_horizons)
from rig.identification.data import TrialHistory
from rig.identification.validation import (HeldOut, InformationCriteria, bootstrap_sd, evidence, heldout_error,
                                           information_criteria)
from sim_bench.params import ModelParams

BOOTSTRAP = 20
FOLDS = 5


@dataclass(frozen=True)
class Identification:
    """The identified model (SI) and how far to trust it."""

    estimate: Estimate
    fit_sigma: np.ndarray
    uncertainty_method: str
    criteria: dict[str, InformationCriteria]
    heldout: HeldOut | None
    campaigns: list[str]
    bootstrap: np.ndarray | None = field(default=None)
    fixed: dict[str, np.ndarray] = field(default_factory=dict)
    """Per fixed parameter with a stated uncertainty the shift [SI] of the free ones it causes (type B)."""

    def covariance(self) -> np.ndarray:
        """Covariance of the free parameters [SI]: the fit's (correlations of the Jacobian's,
        ``fit_sigma`` on the diagonal) plus each fixed parameter's."""
        correlation = np.nan_to_num(self.estimate.correlation(), nan=0.0)
        np.fill_diagonal(correlation, 1.0)
        total = correlation * np.outer(self.fit_sigma, self.fit_sigma)
        for shift in self.fixed.values():
            total = total + np.outer(shift, shift)
        return total

    @property
    def sigma(self) -> np.ndarray:
        """Standard uncertainties [SI], the fit's and the fixed parameters' combined."""
        return np.sqrt(np.diag(self.covariance()))

    def correlation(self) -> np.ndarray:
        """Correlation matrix of the free parameters."""
        sigma = self.sigma
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.covariance() / np.outer(sigma, sigma)

    @property
    def friction_law(self) -> str:
        return self.estimate.problem.friction

    @property
    def names(self) -> tuple[str, ...]:
        return self.estimate.problem.free

    def interval95(self) -> np.ndarray:
        """Half-width of the 95 % interval [SI] with the stated uncertainty."""
        return float(stats.t.ppf(0.975, max(len(self.estimate.problem.trials) - 1, 1))) * self.sigma

    def identified_values(self) -> dict[str, tuple[float, float]]:
        """(value, standard uncertainty) [SI] of each identifiable parameter."""
        return {name: (float(v), float(s)) for name, v, s in zip(self.names, self.estimate.values, self.sigma)
                if self.estimate.identifiable[name]}

    def selection(self) -> dict:
        """The information criteria of each law fitted and, with two, which is preferred and how strongly."""
        out: dict = {law: c.to_json() for law, c in self.criteria.items()}
        if len(self.criteria) == 2:
            ranked = sorted(self.criteria, key=lambda law: self.criteria[law].bic)
            delta = self.criteria[ranked[1]].bic - self.criteria[ranked[0]].bic
            delta_aic = self.criteria[ranked[1]].aic - self.criteria[ranked[0]].aic
            out.update(preferred=ranked[0], delta_bic=delta, delta_aic=delta_aic,
                       evidence=f"{evidence(delta)} for {ranked[0]} friction (ΔBIC = {delta:.1f}, ΔAIC = {delta_aic:.1f})")
        else:
            out.update(preferred=self.friction_law, evidence="one law fitted; name no --friction to compare the laws")
        return out

    def predictable(self) -> dict:
        """How much of the data the fit used: residuals in all and within their horizons, and
        each trial cut short (its horizon) or left out."""
        found = self.estimate.horizons
        return {"residuals": sum(h.residuals for h in found), "used": sum(len(t.times) if t.has_history else 1
                                                                          for t in self.estimate.problem.trials),
                "trials_cut": [h.to_json() for h in found if h.kept < h.residuals]}

    def to_json(self) -> dict:
        """The documented object of ``capsule-rig identify --json``."""
        correlation = self.correlation()
        spreads = self.estimate.spread()
        parameters = {}
        for i, name in enumerate(self.names):
            if self.estimate.identifiable[name]:
                value, half = float(self.estimate.values[i]), float(self.interval95()[i])
                budget = {"fit": float(self.fit_sigma[i]), **{n: abs(float(s[i])) for n, s in self.fixed.items()}}
                parameters[name] = {"value": value, "uncertainty": float(self.sigma[i]), "unit": UNITS[name],
                                    "interval95": [value - half, value + half], "identifiable": True,
                                    "uncertainty_budget": budget}
                if name in spreads:
                    parameters[name].update(per_trial=True, spread=spreads[name])
            else:
                parameters[name] = {"value": None, "uncertainty": None, "unit": UNITS[name], "identifiable": False,
                                    "reason": self.estimate.reasons[name]}
        return {
            "parameters": parameters,
            "correlation": {a: {b: _finite(correlation[i, j]) for j, b in enumerate(self.names) if j != i}
                            for i, a in enumerate(self.names)},
            "friction_law": self.friction_law,
            "information_criteria": self.selection(),
            "rms_mm": _finite(self.estimate.rms * 1e3),
            "heldout_rms_mm_s": None if self.heldout is None else self.heldout.rms * 1e3,
            "heldout_rms_before_mm_s": None if self.heldout is None else self.heldout.rms_before * 1e3,
            "heldout_folds": None if self.heldout is None else self.heldout.folds,
            "converged": self.estimate.converged,
            "starts_agreeing": self.estimate.starts_agreeing,
            "chi2_per_dof": self.estimate.chi2 / max(self.estimate.problem.dof, 1),
            "uncertainty_method": self.uncertainty_method,
            "trials": len(self.estimate.problem.trials),
            "predictable": self.predictable(),
            "campaigns": self.campaigns,
        }


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def identify(trials: list[TrialHistory], base: ModelParams, free: list[str], executor: Executor, friction: str | None = None,
             bootstrap: int = BOOTSTRAP, folds: int = FOLDS, seed: int = 0,
             uncertainties: dict[str, float] | None = None, per_trial: list[str] = ()) -> Identification:
    """Fit ``free`` to ``trials`` from ``base`` (the parameters in force), choose the law, check
    the uncertainty; ``uncertainties``: standard uncertainties [SI] of parameters in force, those
    of the fixed ones propagated into the free ones; ``per_trial``: free parameters that take
    their own value in every trial."""
    trials, per_trial = tuple(trials), tuple(per_trial)
    if friction is not None:
        estimates = {friction: identify_parameters(Problem(trials, base, tuple(free), friction, per_trial=per_trial),
                                                   executor, seed=seed)}
    else:
        coulomb_free = tuple(n for n in free if n not in LAW_COEFFICIENTS)
        coulomb = identify_parameters(Problem(trials, base, coulomb_free, "coulomb",
                                              per_trial=tuple(n for n in per_trial if n in coulomb_free)), executor, seed=seed)
        velocity_problem = Problem(trials, base, tuple(free), "velocity", per_trial=per_trial)
        found = dict(zip(coulomb_free, coulomb.values))
        centre = np.array([found.get(n, s) for n, s in zip(free, velocity_problem.start_values())]) / velocity_problem.scales()
        velocity = identify_parameters(velocity_problem, executor, points=16, rounds=3, keep=2, seed=seed, centre=centre,
                                       spread=1.15)
        estimates = {"coulomb": coulomb, "velocity": velocity}
    shared = shared_horizons(*(e.horizons for e in estimates.values()))
    criteria = {law: information_criteria(e, shared if len(estimates) > 1 else None) for law, e in estimates.items()}
    chosen = estimates[min(criteria, key=lambda law: criteria[law].bic)]
    sigma, method = chosen.sigma, "Jacobian: the larger of (J^T J)^-1 scaled by chi2/dof and cluster-robust over trials"
    if chosen.problem.per_trial:
        method += f"; for {', '.join(chosen.problem.per_trial)} also the trials' spread over sqrt(trials)"
    resampled = None
    if bootstrap >= 2 and len(trials) >= 3:
        resampled = bootstrap_sd(chosen, executor, bootstrap, seed)
        sigma = np.maximum(sigma, resampled)
        method += f"; checked by a bootstrap over trials ({bootstrap} resamples), the larger stated"
    scales = chosen.problem.scales()
    shifts = fixed_parameter_shifts(chosen.problem, chosen.scaled, uncertainties or {}, executor)
    if shifts:
        method += f"; combined with the uncertainties of the fixed {', '.join(shifts)} (linearised, type B)"
    return Identification(
        estimate=chosen, fit_sigma=sigma, uncertainty_method=method, criteria=criteria,
        heldout=heldout_error(chosen, executor, folds) if folds >= 2 else None,
        campaigns=sorted({t.campaign for t in trials}), bootstrap=resampled,
        fixed={name: shift * scales for name, shift in shifts.items()},
    )

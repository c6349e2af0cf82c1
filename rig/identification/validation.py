"""How far an identified model can be trusted: a bootstrap over trials, held-out settings,
and the information criteria that choose between friction laws.

- **Bootstrap**: the trials resampled with replacement and the fit repeated from the
  best estimate; the standard deviation of the refitted values checks the uncertainty
  from the Jacobian (a trial, not a frame, is the unit that scatters). The bootstrap and
  the folds run the velocity law's model at the search's coarser step
  (:func:`rig.identification.fit.searching`).
- **k-fold over settings**: the settings (period, duty, force) dealt into folds in period
  order; each fold's trials are predicted (V_avg over their windows) by the model fitted
  to the other folds. The RMS of measured minus predicted is the held-out error, beside
  that of the parameters in force before the fit.
- **Information criteria**: with the frames' σ scaled by the fit's own residual level
  (a common factor estimated), −2 ln L = n ln(χ²/n); AIC = −2 ln L + 2 p, BIC = −2 ln L +
  p ln n, p the solver's variables (a per-trial parameter once per trial), the scale and
  the per-trial offsets. Evidence by
  ΔBIC (Kass & Raftery): < 2 not worth more than a mention, 2–6 positive, 6–10 strong,
  > 10 very strong.
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np

from rig.identification.fit import Estimate, Horizon, fit_from, searching, within

EVIDENCE = ((2.0, "not worth more than a mention"), (6.0, "positive"), (10.0, "strong"), (math.inf, "very strong"))


def bootstrap_sd(estimate: Estimate, executor: Executor, resamples: int, seed: int = 0) -> np.ndarray:
    """Standard deviation [SI] of the free parameters over ``resamples`` trial resamples."""
    problem = searching(estimate.problem)
    rng = np.random.default_rng(seed)
    draws = [problem.with_trials([problem.trials[i] for i in rng.integers(0, len(problem.trials), len(problem.trials))])
             for _ in range(resamples)]
    fits = [f.result() for f in [executor.submit(fit_from, draw, draw.carry(estimate.scaled, problem), 60)
                                 for draw in draws]]
    values = np.array([draw.reduce(fit.scaled) for draw, fit in zip(draws, fits)]) * problem.scales()
    return values.std(axis=0, ddof=1)


@dataclass(frozen=True)
class HeldOut:
    """Held-out prediction error of V_avg [m/s], identified and as in force before the fit."""

    rms: float
    rms_before: float
    folds: int
    trials: int


def _fold_fit(estimate: Estimate, train: list) -> np.ndarray:
    """One value per free parameter [SI] fitted to the ``train`` trials (runs in a worker)."""
    problem = searching(estimate.problem).with_trials(train)
    return problem.reduce(fit_from(problem, problem.carry(estimate.scaled, estimate.problem), 60).scaled) * problem.scales()


def heldout_error(estimate: Estimate, executor: Executor, folds: int = 5) -> HeldOut | None:
    """k-fold over settings; None with fewer than two settings."""
    problem = estimate.problem
    settings = sorted({t.setting for t in problem.trials})
    if len(settings) < 2:
        return None
    k = min(folds, len(settings))
    fold_of = {setting: i % k for i, setting in enumerate(settings)}
    groups = [([t for t in problem.trials if fold_of[t.setting] != f], [t for t in problem.trials if fold_of[t.setting] == f])
              for f in range(k)]
    fitted = [f.result() for f in [executor.submit(_fold_fit, estimate, train) for train, _ in groups]]
    before = problem.start_values()
    problem = searching(problem)
    errors, errors_before = [], []
    for values, (_, test) in zip(fitted, groups):
        for trial in test:
            errors.append(trial.velocity - problem.window_velocity(values, trial))
            errors_before.append(trial.velocity - problem.window_velocity(before, trial))
    return HeldOut(float(np.sqrt(np.mean(np.square(errors)))), float(np.sqrt(np.mean(np.square(errors_before)))), k, len(errors))


@dataclass(frozen=True)
class InformationCriteria:
    """AIC and BIC of one fit (see the module's docstring)."""

    chi2: float
    n: int
    p: int
    aic: float
    bic: float

    def to_json(self) -> dict:
        return {"chi2": self.chi2, "n": self.n, "p": self.p, "aic": self.aic, "bic": self.bic}


def information_criteria(estimate: Estimate, found: tuple[Horizon, ...] | None = None) -> InformationCriteria:
    """AIC and BIC of ``estimate`` over its trials cut at the horizons ``found`` (its own
    when None), so that fits of different laws are compared on the same residuals."""
    problem = estimate.problem if found is None else within(estimate.full, found)
    chi2 = estimate.chi2 if found is None else float(np.sum(problem.residuals(problem.carry(estimate.scaled,
                                                                                            estimate.problem)) ** 2))
    n = problem.size
    p = problem.width + 1 + sum(t.has_history for t in problem.trials)
    minus_2_log_l = n * math.log(max(chi2, 1e-300) / n)
    return InformationCriteria(chi2, n, p, minus_2_log_l + 2 * p, minus_2_log_l + p * math.log(n))


def evidence(delta_bic: float) -> str:
    """Kass & Raftery's words for a BIC difference ``delta_bic`` >= 0."""
    return next(words for limit, words in EVIDENCE if delta_bic < limit)

"""Does the fit's model describe the data? Tests each fit runs on itself.

A fit whose residuals are far above the noise the data show would otherwise quote a
small uncertainty for a wrong model. Each test returns a :class:`Check`; a fit is
adequate when every check passes, and says why not otherwise (``details["adequate"]``,
``details["adequacy_reason"]``, ``details["adequacy_checks"]``).

The statistics are scale-free (the scatter of the data themselves sets the yardstick,
no noise model is needed); thresholds are set so that clean data trip a check with
probability below about 1e-3, while a systematic misfit (dry friction in a
free vibration, a spring that bends) stands out far beyond them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CURVATURE_T = 4.0
"""|t| of a quadratic term above which a straight line (or a log-linear decay) misfits."""
TREND_T = 4.0
"""|t| of a slope over the trial order above which repeated trials drift."""
RUNS_Z = -4.0
"""z of the runs test on residual signs below which residuals are systematic."""
NOISE_RATIO = 1.5
"""Residual standard deviation over the data's own noise above which the model misfits."""


@dataclass(frozen=True)
class Check:
    """One model check: what it tests, its statistic and threshold, and the reason when it fails."""

    test: str
    statistic: float
    threshold: float
    passed: bool
    reason: str | None = None

    def to_json(self) -> dict:
        return {"test": self.test, "statistic": self.statistic, "threshold": self.threshold, "passed": self.passed}


def details(checks: list[Check]) -> dict:
    """The ``details`` entries of a fit from its checks."""
    failed = [c.reason for c in checks if not c.passed]
    return {
        "adequate": not failed,
        "adequacy_reason": "; ".join(failed) if failed else None,
        "adequacy_checks": [c.to_json() for c in checks],
    }


def added_term_t(design: np.ndarray, y: np.ndarray, extra: np.ndarray, weights: np.ndarray | None = None) -> float:
    """t statistic of the coefficient of column ``extra`` added to a (weighted) least-squares
    fit of ``y`` on ``design``, its standard error from the residual scatter (0 when there
    are too few points)."""
    full = np.column_stack([design, extra])
    y = np.asarray(y, dtype=float)
    if y.size < full.shape[1] + 3 or np.ptp(extra) == 0:
        return 0.0
    root = np.sqrt(np.ones_like(y) if weights is None else np.asarray(weights, dtype=float))
    a, b = full * root[:, None], y * root
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    residual = b - a @ coef
    s2 = float(residual @ residual) / (y.size - full.shape[1])
    if s2 <= 0:
        return 0.0
    return float(coef[-1] / math.sqrt(s2 * np.linalg.inv(a.T @ a)[-1, -1]))


def quadratic_t(x: np.ndarray, y: np.ndarray, weights: np.ndarray | None = None) -> float:
    """t statistic of the quadratic term of a (weighted) fit y = a + b x + q x^2."""
    x = np.asarray(x, dtype=float)
    if np.ptp(x) == 0:
        return 0.0
    u = (x - x.mean()) / np.ptp(x)
    return added_term_t(np.column_stack([np.ones_like(u), u]), y, u * u, weights)


def curvature(t: float, what: str = "the straight line") -> Check:
    """Fails when a quadratic term of t statistic ``t`` is significant: |t| > CURVATURE_T."""
    passed = abs(t) <= CURVATURE_T
    reason = None if passed else (f"{what} misfits: a quadratic term is significant (t = {t:.1f}, "
                                  f"threshold |t| <= {CURVATURE_T:g})")
    return Check(f"quadratic term of {what}, |t| <= {CURVATURE_T:g}", t, CURVATURE_T, passed, reason)


def noise_ratio(residual_sd: float, noise_sd: float, what: str) -> Check:
    """Fails when the fit's residual standard deviation exceeds NOISE_RATIO times the noise
    the data show without the model (:func:`calibration.robust.difference_noise`)."""
    ratio = residual_sd / noise_sd if noise_sd > 0 else 1.0
    passed = ratio <= NOISE_RATIO
    reason = None if passed else (f"the residuals of {what} are {ratio:.1f} times the noise the data show "
                                  f"(threshold <= {NOISE_RATIO:g})")
    return Check(f"residual sd of {what} / noise of the data <= {NOISE_RATIO:g}", ratio, NOISE_RATIO, passed, reason)


def trend(order: np.ndarray, values: np.ndarray, what: str) -> Check:
    """Fails when ``values`` drift with ``order``: |t| of the fitted slope > TREND_T."""
    x, y = np.asarray(order, dtype=float), np.asarray(values, dtype=float)
    t = 0.0
    if x.size >= 4 and np.ptp(x) > 0:
        slope, intercept = np.polyfit(x, y, 1)
        residual = y - (slope * x + intercept)
        s2 = float(residual @ residual) / (x.size - 2)
        sxx = float(((x - x.mean()) ** 2).sum())
        t = float(slope / math.sqrt(s2 / sxx)) if s2 > 0 else (0.0 if slope == 0 else math.copysign(math.inf, slope))
    passed = abs(t) <= TREND_T
    reason = None if passed else f"{what} drift over the trials (slope t = {t:.1f}, threshold |t| <= {TREND_T:g})"
    return Check(f"trend of {what} over the trial order, |t| <= {TREND_T:g}", t, TREND_T, passed, reason)


def runs(residuals: np.ndarray, what: str) -> Check:
    """Wald-Wolfowitz runs test on the signs of ``residuals`` in their order: fails when
    there are far fewer runs than chance gives (z < RUNS_Z), the mark of a model that
    misses a systematic shape."""
    signs = np.sign(np.asarray(residuals, dtype=float))
    signs = signs[signs != 0]
    plus, minus = int((signs > 0).sum()), int((signs < 0).sum())
    z = 0.0
    if plus and minus:
        n = plus + minus
        observed = 1 + int((signs[1:] != signs[:-1]).sum())
        mean = 2.0 * plus * minus / n + 1.0
        variance = (mean - 1.0) * (mean - 2.0) / (n - 1.0)
        z = (observed - mean) / math.sqrt(variance) if variance > 0 else 0.0
    passed = z >= RUNS_Z
    reason = None if passed else (f"the residuals of {what} are systematic (runs test z = {z:.1f}, "
                                  f"threshold z >= {RUNS_Z:g})")
    return Check(f"runs of residual signs of {what}, z >= {RUNS_Z:g}", float(z), RUNS_Z, passed, reason)

"""Friction coefficient mu from tilt trials: mu = tan(theta) at the onset of sliding.

One row per trial. The columns say how the slope was measured: ``angle`` (theta), or
``height`` and ``base`` (the horizontal run, tan theta = h / base), or ``height`` and
``slope`` (the length along the incline, sin theta = h / slope). A trial that Grubbs'
test flags at the 1 % level (an early slip after a jolt) is left out and reported. The value is the mean of the trials, its standard
uncertainty the standard error of the mean, the 95 % interval Student's t.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from calibration.errors import CalibrationError
from calibration.result import Estimate, FitResult, data_and_residual_axes, source_fields
from calibration.table import BenchTable

MIN_TRIALS = 3
OUTLIER_ALPHA = 0.01


def grubbs_outliers(values: np.ndarray, alpha: float = OUTLIER_ALPHA) -> np.ndarray:
    """Mask of outliers by Grubbs' test, repeated (two-sided, level ``alpha`` per step).

    Normal scatter is flagged with probability ``alpha``, which keeps the t interval of
    the remaining trials honest; a trial that slipped early stands out far beyond it.
    """
    outlier = np.zeros(values.size, dtype=bool)
    while (~outlier).sum() > MIN_TRIALS:
        kept = np.flatnonzero(~outlier)
        x = values[kept]
        sd = x.std(ddof=1)
        if sd == 0:
            break
        worst = int(np.argmax(np.abs(x - x.mean())))
        n = x.size
        t = stats.t.ppf(1.0 - alpha / (2 * n), n - 2)
        critical = (n - 1) / math.sqrt(n) * math.sqrt(t * t / (n - 2 + t * t))
        if abs(x[worst] - x.mean()) / sd <= critical:
            break
        outlier[kept[worst]] = True
    return outlier


def fit_friction(mu_trials: np.ndarray, source: BenchTable | None = None, measured: str = "angle") -> FitResult:
    """Friction coefficient from the per-trial values tan(theta) [-]."""
    where = f"{source.path}: " if source else ""
    mu = np.asarray(mu_trials, dtype=float)
    if mu.size < MIN_TRIALS:
        raise CalibrationError(f"{where}{mu.size} tilt trials, at least {MIN_TRIALS} are needed")
    outlier = grubbs_outliers(mu)
    kept = mu[~outlier]
    if kept.size < MIN_TRIALS:
        raise CalibrationError(f"{where}only {kept.size} tilt trials agree, at least {MIN_TRIALS} are needed")
    mean = float(kept.mean())
    sd = float(kept.std(ddof=1))
    dof = kept.size - 1
    estimate = Estimate("mu", mean, sd / math.sqrt(kept.size), "1", dof)
    low, high = estimate.interval95
    details = {
        "trials": int(mu.size),
        "trials_used": int(kept.size),
        "rejected_trials": [int(i) + 1 for i in np.flatnonzero(outlier)],
        "mu_per_trial": [float(v) for v in mu],
        "standard_deviation": sd,
        "interval95": [low, high],
        "angle_deg_mean": math.degrees(math.atan(mean)),
        "measured": measured,
    }
    trial_numbers = np.arange(1, mu.size + 1)

    def draw(figure) -> None:
        title = f"{estimate.text()}  (95 %: {low:.4f} … {high:.4f}, sd {sd:.4f}, n = {kept.size})"
        top, bottom = data_and_residual_axes(figure, title, source and str(source.path))
        top.plot(trial_numbers[~outlier], mu[~outlier], "o", color="tab:blue", label="trial μ = tan θ")
        if outlier.any():
            top.plot(trial_numbers[outlier], mu[outlier], "x", ms=9, color="tab:red", label="rejected trial")
        top.axhline(mean, color="k", lw=1.2, label="mean")
        top.axhspan(low, high, color="tab:green", alpha=0.15, label="95 % interval of the mean")
        top.axhspan(mean - sd, mean + sd, color="0.5", alpha=0.1, label="± 1 sd")
        top.set_ylabel("μ")
        top.legend(loc="best", fontsize=8)
        bottom.plot(trial_numbers, mu - mean, "o", ms=4, color="k")
        bottom.set_xlabel("trial")

    return FitResult(
        kind="friction",
        method=f"tilt test (mu = tan theta, from {measured}), mean of trials with Student-t interval",
        estimates=[estimate],
        details=details,
        **source_fields(source),
        draw=draw,
    )


def friction_from_table(table: BenchTable) -> FitResult:
    """Fit a tilt-trial file: columns angle, or height and base, or height and slope."""
    if table.has("angle"):
        theta = table.require("angle", "rad", lambda a: (a > 0) & (a < math.pi / 2),
                              "is not an incline angle (0 to 90 deg, exclusive)")
        return fit_friction(np.tan(theta), table, "angle")
    if not table.has("height"):
        raise CalibrationError(
            f"{table.path}: a tilt-trial file needs column angle_<unit>, or height_<unit> with base_<unit> "
            f"or slope_<unit>"
        )
    height = table.require("height", "m", lambda h: h > 0, "is not a positive height")
    if table.has("base"):
        base = table.require("base", "m", lambda b: b > 0, "is not a positive length")
        return fit_friction(height / base, table, "height and base")
    if table.has("slope"):
        slope = table.require("slope", "m", lambda s: s > 0, "is not a positive length")
        too_high = np.flatnonzero(height >= slope)
        if too_high.size:
            row = int(too_high[0])
            raise CalibrationError(
                f"{table.path}: row {table.row_of(row)}: height {height[row] * 1e3:g} mm is not below the "
                f"slope length {slope[row] * 1e3:g} mm"
            )
        return fit_friction(height / np.sqrt(slope**2 - height**2), table, "height and slope length")
    raise CalibrationError(f"{table.path}: column height needs base_<unit> or slope_<unit> beside it")

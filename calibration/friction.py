"""Friction coefficient mu from tilt trials: mu = tan(theta) at the onset of sliding.

One row per trial. The columns say how the slope was measured: ``angle`` (theta), or
``height`` and ``base`` (the horizontal run, tan theta = h / base), or ``height`` and
``slope`` (the length along the incline, sin theta = h / slope). A trial that Grubbs'
test flags at the 1 % level (an early slip after a jolt) is left out and reported. The value is the mean of the trials, its standard
uncertainty the standard error of the mean (type A) combined with the declared
protractor or ruler resolution and accuracy (type B, :mod:`calibration.budget`: a
resolution varies from trial to trial and averages down by sqrt(n), an accuracy is the
same in every trial and does not), the 95 % interval Student's t with
Welch-Satterthwaite's degrees of freedom. The spread is the standard deviation of the
trials used: what one trial scatters by, which a prediction of one trial needs. A
``trial`` column (no unit) numbers the trials in the report. Model check: the trials
must not drift with their order (:func:`calibration.adequacy.trend`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from calibration import adequacy
from calibration.budget import Instruments, Term, accuracy_u, combine, label, resolution_u
from calibration.errors import CalibrationError
from calibration.result import Estimate, FitResult, data_and_residual_axes, source_fields
from calibration.table import BenchTable

MIN_TRIALS = 3
OUTLIER_ALPHA = 0.01
DEG = math.pi / 180.0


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


@dataclass(frozen=True)
class Reading:
    """One measured column of the tilt test: d mu / d reading per trial and its instrument's
    resolution and accuracy [SI of the reading], and how a budget line names them."""

    what: str
    sensitivity: np.ndarray
    resolution: float | None
    accuracy: float | None
    unit: str
    scale: float


def _type_b(readings: list[Reading], kept: np.ndarray) -> list[Term]:
    """Budget terms of mu from the declared instrument figures of ``readings`` (trials ``kept``)."""
    terms = []
    n = int(kept.sum())
    for reading in readings:
        s = reading.sensitivity[kept]
        if reading.resolution:
            u = float(np.sqrt(np.mean(s**2))) * resolution_u(reading.resolution) / math.sqrt(n)
            terms.append(Term(label(f"{reading.what} resolution", reading.resolution / reading.scale, reading.unit,
                                    "resolution"), np.array([[u * u]])))
        if reading.accuracy:
            u = abs(float(np.mean(s))) * accuracy_u(reading.accuracy)
            terms.append(Term(label(f"{reading.what} accuracy", reading.accuracy / reading.scale, reading.unit,
                                    "accuracy"), np.array([[u * u]])))
    return terms


def fit_friction(mu_trials: np.ndarray, source: BenchTable | None = None, measured: str = "angle",
                 readings: list[Reading] = (), trial_labels: list[str] | None = None) -> FitResult:
    """Friction coefficient from the per-trial values tan(theta) [-]; ``readings`` carry the
    declared type-B figures, ``trial_labels`` the trials' names (default 1, 2, ...)."""
    where = f"{source.path}: " if source else ""
    mu = np.asarray(mu_trials, dtype=float)
    labels = list(trial_labels) if trial_labels is not None else [str(i + 1) for i in range(mu.size)]
    if mu.size < MIN_TRIALS:
        raise CalibrationError(f"{where}{mu.size} tilt trials, at least {MIN_TRIALS} are needed")
    outlier = grubbs_outliers(mu)
    kept = mu[~outlier]
    if kept.size < MIN_TRIALS:
        raise CalibrationError(f"{where}only {kept.size} tilt trials agree, at least {MIN_TRIALS} are needed")
    mean = float(kept.mean())
    sd = float(kept.std(ddof=1))
    dof = kept.size - 1
    type_a = sd / math.sqrt(kept.size)
    [estimate], _, budget = combine([Estimate("mu", mean, type_a, "1", dof, spread=sd)], np.array([[type_a**2]]),
                                    _type_b(list(readings), ~outlier))
    low, high = estimate.interval95
    order = np.flatnonzero(~outlier)
    details = {
        "trials": int(mu.size),
        "trials_used": int(kept.size),
        "rejected_trials": [_label_value(labels[i]) for i in np.flatnonzero(outlier)],
        "mu_per_trial": [float(v) for v in mu],
        "standard_deviation": sd,
        "interval95": [low, high],
        "angle_deg_mean": math.degrees(math.atan(mean)),
        "measured": measured,
        "spread": sd,
        "uncertainty_budget": budget,
        **adequacy.details([adequacy.trend(order, kept, "the trial values of mu")]),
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


def _label_value(text: str) -> int | str:
    """A trial label as written: an integer where it is one."""
    try:
        number = float(text)
    except ValueError:
        return text
    return int(number) if number.is_integer() else text


def _refuse(options: Instruments, names: tuple[str, ...], measured: str, instead: str, table: BenchTable) -> None:
    """Refuse an instrument figure (option ``name``, edge unit suffix) this file's columns do not use."""
    for name in names:
        if getattr(options, name.rsplit("_", 1)[0]) is not None:
            raise CalibrationError(f"{table.path}: {name} is given, but this file measures the {measured} "
                                   f"(declare {instead} instead)")


def friction_from_table(table: BenchTable, instruments: Instruments = Instruments()) -> FitResult:
    """Fit a tilt-trial file: columns angle, or height and base, or height and slope.

    ``instruments`` declares the protractor (angle) or ruler (lengths) resolution and
    accuracy; the figures of the other instrument are refused.
    """
    trial = table.label("trial")
    labels = list(trial.values) if trial is not None else None

    def fit(mu: np.ndarray, measured: str, readings: list[Reading]) -> FitResult:
        return fit_friction(mu, table, measured, readings, labels)

    if table.has("angle"):
        theta = table.require("angle", "rad", lambda a: (a > 0) & (a < math.pi / 2),
                              "is not an incline angle (0 to 90 deg, exclusive)")
        _refuse(instruments, ("length_resolution_mm", "length_accuracy_mm"), "angle", "angle_resolution_deg, "
                "angle_accuracy_deg", table)
        reading = Reading("protractor", 1.0 / np.cos(theta) ** 2, instruments.angle_resolution,
                          instruments.angle_accuracy, "deg", DEG)
        return fit(np.tan(theta), "angle", [reading])
    if not table.has("height"):
        raise CalibrationError(
            f"{table.path}: a tilt-trial file needs column angle_<unit>, or height_<unit> with base_<unit> "
            f"or slope_<unit>"
        )
    height = table.require("height", "m", lambda h: h > 0, "is not a positive height")
    _refuse(instruments, ("angle_resolution_deg", "angle_accuracy_deg"), "lengths", "length_resolution_mm, "
            "length_accuracy_mm", table)

    def ruler(what: str, sensitivity: np.ndarray) -> Reading:
        return Reading(f"ruler ({what})", sensitivity, instruments.length_resolution, instruments.length_accuracy,
                       "mm", 1e-3)

    if table.has("base"):
        base = table.require("base", "m", lambda b: b > 0, "is not a positive length")
        return fit(height / base, "height and base", [ruler("height", 1.0 / base), ruler("base", -height / base**2)])
    if table.has("slope"):
        slope = table.require("slope", "m", lambda s: s > 0, "is not a positive length")
        too_high = np.flatnonzero(height >= slope)
        if too_high.size:
            row = int(too_high[0])
            raise CalibrationError(
                f"{table.path}: row {table.row_of(row)}: height {height[row] * 1e3:g} mm is not below the "
                f"slope length {slope[row] * 1e3:g} mm"
            )
        run = np.sqrt(slope**2 - height**2)
        return fit(height / run, "height and slope length",
                   [ruler("height", slope**2 / run**3), ruler("slope length", -height * slope / run**3)])
    raise CalibrationError(f"{table.path}: column height needs base_<unit> or slope_<unit> beside it")

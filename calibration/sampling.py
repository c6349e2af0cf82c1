"""Draws of calibrated values for a Monte Carlo over the calibration.

Each draw is Gaussian with the stated standard uncertainties and correlations
(:meth:`calibration.CalibrationFile.correlation`), truncated to each quantity's physical
range (:mod:`calibration.quantities`) by redrawing the whole vector, so correlated
values stay consistent. With ``per_trial=True`` a value that states a trial-to-trial
spread (mu) is drawn as one trial sees it: its mean's uncertainty and its spread
combined, the spread independent of everything else.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from calibration.errors import CalibrationError
from calibration.quantities import QUANTITIES

MAX_ROUNDS = 200
"""Redraw rounds for values outside their range before giving up."""
EIGEN_TOLERANCE = 1e-9
"""Relative size of a negative eigenvalue of the correlation matrix still taken as zero."""


def _entries(source) -> Mapping:
    values = source if isinstance(source, Mapping) else getattr(source, "values", None)
    if not isinstance(values, Mapping):
        raise TypeError("draw() takes a CalibrationFile or a mapping of name -> CalibrationValue")
    return values


def _correlation(values: Mapping, a: str, b: str) -> float:
    if a == b:
        return 1.0
    for first, second in ((a, b), (b, a)):
        stated = getattr(values[first], "correlation", None) or {}
        if second in stated:
            return float(stated[second])
    return 0.0


def _inside(allowed, x: np.ndarray) -> np.ndarray:
    """Vectorised :meth:`calibration.quantities.Range.contains`."""
    above = x > allowed.low if allowed.low_open else x >= allowed.low
    below = x < allowed.high if allowed.high_open else x <= allowed.high
    return np.isfinite(x) & above & below


def draw(file_or_values, names: Sequence[str], n: int, rng: np.random.Generator,
         per_trial: bool = False) -> dict[str, np.ndarray]:
    """``n`` joint draws of the values ``names`` [SI]: name -> array of ``n``.

    ``file_or_values`` is a :class:`calibration.CalibrationFile` or its ``values`` mapping.
    A value stated without an uncertainty is drawn as its value. A name not in the file,
    a correlation matrix that is not positive semi-definite, or a range the draws hardly
    ever fall in raises :class:`CalibrationError` naming the values.
    """
    values = _entries(file_or_values)
    names = list(names)
    missing = [name for name in names if name not in values]
    if missing:
        raise CalibrationError(f"value {missing[0]!r} is not in the calibration (it has: {', '.join(sorted(values)) or 'none'})")
    if n < 0:
        raise CalibrationError(f"number of draws n = {n} is outside the allowed range >= 0")
    mean = np.array([values[name].value for name in names], dtype=float)
    u = np.array([values[name].uncertainty or 0.0 for name in names], dtype=float)
    spread = np.array([(values[name].spread or 0.0) if per_trial else 0.0 for name in names], dtype=float)
    covariance = np.array([[_correlation(values, a, b) for b in names] for a in names]) * np.outer(u, u)
    covariance += np.diag(spread**2)
    eigenvalues, vectors = np.linalg.eigh(covariance)
    if eigenvalues.size and eigenvalues.min() < -EIGEN_TOLERANCE * max(eigenvalues.max(), 1e-300):
        raise CalibrationError(f"the stated correlations of {', '.join(names)} are inconsistent "
                               f"(their correlation matrix is not positive semi-definite)")
    factor = vectors * np.sqrt(np.clip(eigenvalues, 0.0, None))
    ranges = [QUANTITIES[name].range if name in QUANTITIES else None for name in names]
    out = np.empty((n, len(names)))
    todo = np.arange(n)
    for _ in range(MAX_ROUNDS):
        if todo.size == 0:
            break
        sample = mean + rng.standard_normal((todo.size, len(names))) @ factor.T
        inside = np.ones(todo.size, dtype=bool)
        for column, allowed in enumerate(ranges):
            if allowed is not None:
                inside &= _inside(allowed, sample[:, column])
        out[todo[inside]] = sample[inside]
        todo = todo[~inside]
    if todo.size:
        raise CalibrationError(f"{todo.size} of {n} draws of {', '.join(names)} stay outside the physical range "
                               f"after {MAX_ROUNDS} rounds (an uncertainty far larger than the value?)")
    return {name: out[:, column].copy() for column, name in enumerate(names)}

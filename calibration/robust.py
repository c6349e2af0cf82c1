"""Robust noise scale and outlier flags shared by the fits."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import median_filter

MAD_TO_SIGMA = 1.482602218505602
"""Scale of the median absolute deviation to the standard deviation of normal noise."""


def robust_sigma(residuals: np.ndarray) -> float:
    """Standard deviation of the noise in ``residuals`` from their median absolute deviation."""
    r = np.asarray(residuals, dtype=float)
    return float(MAD_TO_SIGMA * np.median(np.abs(r - np.median(r))))


def spikes(signal: np.ndarray, window: int = 9, threshold: float = 6.0) -> np.ndarray:
    """Boolean mask of samples that stand out of a running median by > threshold sigma.

    For signals sampled densely against their variation (a force ramp, a laser trace):
    the running median follows the signal and leaves the noise and the spikes; the
    noise sigma comes from successive differences (the residuals from a running median
    are zero wherever a sample is its window's median, which would shrink their spread).
    """
    y = np.asarray(signal, dtype=float)
    if y.size < window:
        return np.zeros(y.size, dtype=bool)
    residual = y - median_filter(y, size=window, mode="nearest")
    sigma = robust_sigma(np.diff(y)) / np.sqrt(2.0)
    if sigma == 0:
        return np.abs(residual) > 0
    return np.abs(residual) > threshold * sigma


def difference_noise(signal: np.ndarray, order: int = 4) -> float:
    """Standard deviation of white noise on a smooth, evenly sampled ``signal``, from its
    ``order``-th differences (robustly): a smooth signal's high differences vanish, the
    noise's grow by sqrt(binomial(2 order, order)). Signal that is not smooth on the scale
    of ``order`` samples leaks in and raises the figure, never lowers it."""
    from math import comb, sqrt

    y = np.asarray(signal, dtype=float)
    if y.size <= order + 2:
        return 0.0
    return robust_sigma(np.diff(y, order)) / sqrt(comb(2 * order, order))

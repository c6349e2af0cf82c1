"""Displacement to velocity: per-frame estimators and the window average of eq. (14)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TrackingError

VELOCITY_METHODS = ("savgol", "central")


def velocity(t_s: np.ndarray, x: np.ndarray, method: str = "savgol", window_frames: int = 7, polyorder: int = 2) -> np.ndarray:
    """dx/dt per frame, in x-units per second; NaN where x is NaN.

    ``central``: central differences (one-sided at the ends). ``savgol``: the derivative
    of a local least-squares polynomial of ``polyorder`` over ``window_frames`` frames
    (odd), which lowers noise without shifting events in time. Gaps are bridged linearly
    for the filter only.
    """
    if method not in VELOCITY_METHODS:
        raise TrackingError(f"velocity method={method!r} is not one of {VELOCITY_METHODS}")
    t = np.asarray(t_s, dtype=np.float64)
    xv = np.asarray(x, dtype=np.float64)
    good = np.isfinite(xv)
    out = np.full(xv.shape, np.nan)
    if good.sum() < 3:
        return out
    filled = np.interp(t, t[good], xv[good])
    if method == "central":
        out = np.gradient(filled, t)
    else:
        if window_frames < polyorder + 2 or window_frames % 2 == 0:
            raise TrackingError(f"savgol window_frames={window_frames} must be odd and > polyorder+1={polyorder + 1}")
        dt = float(np.median(np.diff(t)))
        w = min(window_frames, (len(t) // 2) * 2 - 1)
        if w <= polyorder:
            out = np.gradient(filled, t)
        else:
            out = savgol_derivative(filled, w, polyorder, dt)
    out[~good] = np.nan
    return out


def savgol_derivative(x: np.ndarray, window: int, polyorder: int, delta: float) -> np.ndarray:
    """First derivative of ``x`` (samples ``delta`` apart) by a Savitzky–Golay filter: at
    each sample, the slope of the least-squares polynomial of ``polyorder`` over the
    ``window`` (odd, <= len(x)) samples centred on it; within half a window of either end,
    the slope of the polynomial fitted to the first or last ``window`` samples there
    (``scipy.signal.savgol_filter(x, window, polyorder, deriv=1, delta=delta, mode="interp")``)."""
    half = window // 2
    offsets = np.arange(-half, half + 1, dtype=np.float64)
    slope = np.linalg.pinv(offsets[:, None] ** np.arange(polyorder + 1))[1] / delta
    out = np.correlate(x, slope, mode="same")
    for start, ends in ((0, np.arange(half)), (len(x) - window, np.arange(len(x) - half, len(x)))):
        fit = np.polyder(np.polyfit(np.arange(window, dtype=np.float64), x[start:start + window], polyorder))
        out[ends] = np.polyval(fit, ends - start) / delta
    return out


@dataclass(frozen=True)
class AverageVelocity:
    """v_avg = (X(t0 + Δt) - X(t0)) / Δt (paper eq. 14) and its standard uncertainty."""

    value: float
    sigma: float
    t0: float
    t1: float


def average_velocity(t_s: np.ndarray, x: np.ndarray, sigma_x: np.ndarray, t0: float, t1: float,
                     scale_rel_sigma: float = 0.0) -> AverageVelocity:
    """Eq. (14) between ``t0`` and ``t1`` (same clock as ``t_s``), X linearly interpolated
    between the frames around each end; lost frames (NaN) are skipped.

    The uncertainty combines the position uncertainty at both ends and the scale's
    relative uncertainty (which scales the whole displacement).
    """
    t = np.asarray(t_s, dtype=np.float64)
    xv = np.asarray(x, dtype=np.float64)
    sv = np.asarray(sigma_x, dtype=np.float64)
    good = np.isfinite(xv)
    if good.sum() < 2:
        raise TrackingError("fewer than two tracked frames: no average velocity")
    tg, xg, sg = t[good], xv[good], np.where(np.isfinite(sv[good]), sv[good], 0.0)
    if not t1 > t0:
        raise TrackingError(f"window {t0:.6g}:{t1:.6g} s must have t1 > t0")
    lo, hi = tg[0] - 1e-9, tg[-1] + 1e-9
    if t0 < lo or t1 > hi:
        raise TrackingError(f"window {t0:.6g}:{t1:.6g} s is outside the tracked span {tg[0]:.6g}:{tg[-1]:.6g} s")
    x0, x1 = np.interp(t0, tg, xg), np.interp(t1, tg, xg)
    s0, s1 = np.interp(t0, tg, sg), np.interp(t1, tg, sg)
    dt = t1 - t0
    value = (x1 - x0) / dt
    sigma = float(np.hypot(np.hypot(s0, s1) / dt, value * scale_rel_sigma))
    return AverageVelocity(float(value), sigma, float(t0), float(t1))

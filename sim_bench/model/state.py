"""Conversion between the public state (Xm, Vm, Xc, Vc) and the kernels' (Xr, Vr, Xc, Vc)."""

from __future__ import annotations

import numpy as np


def kernel_state(x0) -> np.ndarray:
    """u = (Xr, Vr, Xc, Vc) from x = (Xm, Vm, Xc, Vc) [m, m/s, m, m/s]; rest when x0 is None."""
    if x0 is None:
        return np.zeros(4)
    x = np.asarray(x0, dtype=float)
    if x.shape != (4,) or not np.all(np.isfinite(x)):
        raise ValueError(f"x0 must be four finite numbers (Xm, Vm, Xc, Vc) in SI units, got {x0!r}")
    return np.array([x[0] - x[2], x[1] - x[3], x[2], x[3]])


def public_state(u) -> np.ndarray:
    """x = (Xm, Vm, Xc, Vc) from u = (Xr, Vr, Xc, Vc)."""
    return np.array([u[2] + u[0], u[3] + u[1], u[2], u[3]])

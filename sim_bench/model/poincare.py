"""The stroboscopic (Poincaré) map at t = kT with its exact Jacobian, for continuation methods.

z = (Xr, Vr, Vc) [m, m/s, m/s] at phase 0 of the forcing.  The Jacobian is the
product of the per-mode flow matrices (``modes.flow_jacobian``) and the
saltation matrices of stick and reversal events (``modes.saltation_matrix``),
after the start term ``modes.start_jacobian``: from a capsule stuck at phase 0 a
Vc perturbation becomes one of Vr (the magnet keeps its speed).  While the
capsule is stuck the Vc row is zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bench.model import stroboscopic as sb
from sim_bench.model.modes import pack
from sim_bench.model.stepper import N_STATS, OK, S_FMAX, S_TK1, S_TK2, S_TSTICK, S_XRMAX, S_XRMIN
from sim_bench.params import Excitation, ModelParams


@dataclass(frozen=True)
class MapImage:
    """P^n(z), its Jacobian d P^n / d z (3x3), the states after each period (n x 3),
    the capsule displacement over the n periods [m] and the orbit measures."""

    z: np.ndarray
    jacobian: np.ndarray
    trajectory: np.ndarray
    displacement: float
    max_force: float
    xr_min: float
    xr_max: float
    time_in_k1: float
    time_in_k2: float
    time_stuck: float


def period_map(params: ModelParams, excitation: Excitation, z, n: int = 1) -> MapImage:
    """Apply the stroboscopic map n times to z = (Xr, Vr, Vc); the start mode follows eqs. (7)-(9)."""
    z = np.asarray(z, dtype=float)
    if z.shape != (3,) or not np.all(np.isfinite(z)) or n < 1:
        raise ValueError(f"z must be three finite numbers (Xr, Vr, Vc) and n >= 1, got {z!r}, n={n}")
    p = pack(params, excitation.force, excitation.time_constant)
    end = np.zeros(3)
    stats = np.zeros(N_STATS)
    jac = np.eye(3)
    trajectory = np.zeros((n, 3))
    status, dxc = sb.run_periods(p, excitation.period, excitation.duty, excitation.force, z, n, end, stats, jac, trajectory)
    if status != OK:
        raise RuntimeError("mode switches chatter without time advancing")
    return MapImage(
        z=end,
        jacobian=jac,
        trajectory=trajectory,
        displacement=float(dxc),
        max_force=float(stats[S_FMAX]),
        xr_min=float(stats[S_XRMIN]),
        xr_max=float(stats[S_XRMAX]),
        time_in_k1=float(stats[S_TK1]),
        time_in_k2=float(stats[S_TK2]),
        time_stuck=float(stats[S_TSTICK]),
    )

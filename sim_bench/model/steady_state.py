"""Steady periodic response of the capsule and its solution measures (eqs. 12-13)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sim_bench.model import stroboscopic as sb
from sim_bench.model.modes import pack
from sim_bench.model.state import kernel_state, public_state
from sim_bench.model.stepper import OK
from sim_bench.params import Excitation, ModelParams

DEFAULT_MAX_PERIODS = 2000
DEFAULT_TOL = 1e-10
DEFAULT_MAX_MULTIPLICITY = 8


@dataclass(frozen=True)
class SteadyState:
    """Steady orbit of the capsule under one excitation.

    velocity: V_avg over the orbit's true period (multiplicity x T) [m/s];
    max_force: A_f = max |fmc| over the orbit [N]; multiplicity: orbit period in
    forcing periods; xr_min, xr_max: extremes of Xr [m]; touches_k1, touches_k2,
    capsule_sticks: whether the orbit contacts k1, k2 or has a stick phase;
    converged, periods (forcing periods simulated), residual (scaled closure
    error over the orbit's period); state: (Xm, Vm, Xc, Vc) at the orbit's start
    (phase 0) [SI]; accelerated: the orbit came from Newton's method (then spectral_radius is
    its monodromy's, below 1); message: why it did not converge, else "".
    """

    excitation: Excitation
    velocity: float
    max_force: float
    multiplicity: int
    xr_min: float
    xr_max: float
    touches_k1: bool
    touches_k2: bool
    capsule_sticks: bool
    converged: bool
    periods: int
    residual: float
    state: np.ndarray
    accelerated: bool
    spectral_radius: float
    message: str


def orbit_kernel_inputs(params: ModelParams, excitation: Excitation):
    """Packed parameters and (period, duty, force) for the kernels."""
    return pack(params, excitation.force, excitation.time_constant), excitation.period, excitation.duty, excitation.force


def result_from_kernel(params: ModelParams, excitation: Excitation, out: np.ndarray) -> SteadyState:
    """Turn ``find_orbit``'s output vector into a SteadyState."""
    status = int(out[sb.O_STATUS])
    mult = max(int(out[sb.O_MULT]), 1)
    converged = bool(out[sb.O_CONVERGED]) and status == OK
    if status != OK:
        message = "mode switches chatter without time advancing"
    elif not converged:
        message = f"no periodic orbit of multiplicity <= its limit within {int(out[sb.O_PERIODS])} periods"
    else:
        message = ""
    u = np.array([out[sb.O_XR], out[sb.O_VR], out[sb.O_XC], out[sb.O_VC]])
    t_orbit = mult * excitation.period
    return SteadyState(
        excitation=excitation,
        velocity=float(out[sb.O_DXC] / t_orbit),
        max_force=float(out[sb.O_FMAX]),
        multiplicity=mult,
        xr_min=float(out[sb.O_XRMIN]),
        xr_max=float(out[sb.O_XRMAX]),
        touches_k1=bool(out[sb.O_TK1] > 0.0),
        touches_k2=bool(out[sb.O_TK2] > 0.0),
        capsule_sticks=bool(out[sb.O_TSTICK] > 0.0),
        converged=converged,
        periods=int(out[sb.O_PERIODS]),
        residual=float(out[sb.O_RESIDUAL]),
        state=public_state(u),
        accelerated=bool(out[sb.O_NEWTON]),
        spectral_radius=float(out[sb.O_RHO]),
        message=message,
    )


def steady_state(
    params: ModelParams,
    excitation: Excitation,
    x0=None,
    *,
    max_periods: int = DEFAULT_MAX_PERIODS,
    tol: float = DEFAULT_TOL,
    max_multiplicity: int = DEFAULT_MAX_MULTIPLICITY,
    accelerate: bool = True,
) -> SteadyState:
    """Iterate the stroboscopic map from x0 (rest if None) to a periodic orbit.

    x0 = (Xm, Vm, Xc, Vc) [m, m/s, m, m/s] at phase 0 of the forcing.  The orbit
    closes when the scaled max-norm of z_k - z_{k-n} is below ``tol`` for the
    smallest n <= ``max_multiplicity``; its period is n only when every shorter
    closure error exceeds CLOSURE_SEPARATION times the n-period one and the
    event-location noise (``stroboscopic.separated``), so neither a slowly
    rotating transient nor a period-1 orbit closed to about ``tol`` counts as
    period n.  ``accelerate`` enables Newton's method on P^n with a stability and
    approach check.  When D * P_d exceeds the friction threshold no bounded orbit
    exists; the result then covers one period and says so.
    Measures of a result that did not converge describe the last orbit tried.
    """
    if max_periods < 1 or max_multiplicity < 1 or not tol > 0:
        raise ValueError("max_periods and max_multiplicity must be >= 1 and tol > 0")
    p, period, duty, force = orbit_kernel_inputs(params, excitation)
    out = np.zeros(sb.N_OUT)
    runaway = runs_away(params, excitation)
    periods = 1 if runaway else int(max_periods)
    sb.find_orbit(p, period, duty, force, kernel_state(x0), periods, float(tol), int(max_multiplicity), bool(accelerate), out)
    result = result_from_kernel(params, excitation, out)
    if runaway:
        mean = excitation.duty * excitation.force
        result = replace(
            result,
            converged=False,
            message=(
                f"mean force D*P_d = {mean * 1e3:.4g} mN exceeds the friction threshold "
                f"Pf = {params.friction_force * 1e3:.4g} mN: the capsule accelerates without bound"
            ),
        )
    return result


def runs_away(params: ModelParams, excitation: Excitation) -> bool:
    """True when no bounded orbit exists: the momentum gains at least (D P_d - Pf) T per period."""
    return excitation.duty * excitation.force > params.friction_force

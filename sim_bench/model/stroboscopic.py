"""Stroboscopic map z_k -> z_{k+1} at t = kT and its Newton-accelerated fixed points.

z = (Xr, Vr, Vc) is the reduced state at the start of a period.  The kernel
``find_orbit`` iterates the map from a start state, detects period-n closure, and
every few periods tries Newton's method on P^n(z) = z with the exact monodromy
matrix.  A Newton result is accepted only when it is a stable fixed point
(spectral radius of the monodromy below 1) and the plain iterates were
approaching it, so it is the attractor reached from the start state.

A period-n closure is told from a period-d one (d < n) by scale, not by the
absolute tolerance alone: the states d periods apart must differ by
CLOSURE_SEPARATION times more than the n-period closure error and the
event-location noise (``separated``).

Under the RL excitation every period starts from the periodic current
(``modes.periodic_drive``), which the current returns to after each period, so
the map stays a map of z alone.

``find_orbit``'s own steps (``_newton``, ``_orbit_period``, ``_measure_orbit``) are
inlined into it by numba: compiled each on its own (typed, linked with what it calls,
optimised, given a Python entry point and cached), they made the steady-state kernels'
compile half as long again.
"""

from __future__ import annotations

import numpy as np
from numba import int64, njit

from sim_bench.model import lapack
from sim_bench.model.modes import P_TAU, P_TOL_V, P_TOL_X, P_VSCALE, P_XSCALE, periodic_drive, start_jacobian
from sim_bench.model.stepper import (
    N_STATS,
    OK,
    S_FMAX,
    S_TK1,
    S_TK2,
    S_TSTICK,
    S_XRMAX,
    S_XRMIN,
    advance_period,
    initial_mode,
    new_stats,
)

# layout of the kernel's output vector
(
    O_XR,
    O_VR,
    O_XC,
    O_VC,
    O_MULT,
    O_CONVERGED,
    O_PERIODS,
    O_RESIDUAL,
    O_DXC,
    O_FMAX,
    O_XRMIN,
    O_XRMAX,
    O_TK1,
    O_TK2,
    O_TSTICK,
    O_STATUS,
    O_RHO,
    O_NEWTON,
) = range(18)
N_OUT = 18

NEWTON_WARMUP = 6
NEWTON_ITERATIONS = 10
NEWTON_ATTEMPT_BELOW = 0.05
# a period-n closure counts only when every shorter closure error is this much larger than
# the n-period one and than the event-location noise, so that neither a slowly rotating
# transient nor a period-d orbit that closes only to about its tolerance is taken for period n
CLOSURE_SEPARATION = 1e3
# closure errors up to this many (scaled) event tolerances are what event location alone leaves
EVENT_NOISE = 10.0


@njit(cache=True)
def distance(p, a, b):
    """Scaled max-norm distance of two reduced states (Xr, Vr, Vc)."""
    dx = abs(a[0] - b[0]) / p[P_XSCALE]
    dv = abs(a[1] - b[1]) / p[P_VSCALE]
    dc = abs(a[2] - b[2]) / p[P_VSCALE]
    return max(dx, max(dv, dc))


@njit(cache=True)
def closure_noise(p):
    """Scaled closure error [-] that the event tolerances alone can leave between equal states."""
    return EVENT_NOISE * max(p[P_TOL_X] / p[P_XSCALE], p[P_TOL_V] / p[P_VSCALE])


@njit(cache=True)
def separated(p, shorter, closure, tol):
    """Whether a d-period closure error ``shorter`` shows truly different states next to the
    n-period closure error ``closure`` (d < n), so the orbit's period is n rather than d.

    Both are scaled distances (``distance``).  Consecutive states of a period-n orbit
    differ on the order of the state scales; those of a period-d orbit read n periods
    apart differ by what the n-period closure error and the event tolerances leave.
    A shorter closure error below ``tol`` is a closure by itself.
    """
    return shorter >= tol and shorter > CLOSURE_SEPARATION * max(closure, closure_noise(p))


@njit(cache=True)
def merge_stats(total, part):
    """Fold the statistics of one period into those of an orbit."""
    total[S_FMAX] = max(total[S_FMAX], part[S_FMAX])
    total[S_XRMIN] = min(total[S_XRMIN], part[S_XRMIN])
    total[S_XRMAX] = max(total[S_XRMAX], part[S_XRMAX])
    total[S_TK1] += part[S_TK1]
    total[S_TK2] += part[S_TK2]
    total[S_TSTICK] += part[S_TSTICK]


@njit(cache=True, nogil=True)
def run_periods(p, period, duty, force, z, n, z_out, stats, jac, intermediate):
    """P^n(z): n periods from reduced state z with its mode from eqs. (7)-(9).

    Writes the end state to z_out, the orbit statistics to stats, the monodromy
    to jac and the state after each period to intermediate[k].  Returns
    (status, capsule displacement [m]).
    """
    u = np.array([z[0], z[1], 0.0, z[2]])
    mode = np.zeros(2, dtype=np.int64)
    initial_mode(p, u, mode)
    part = np.zeros(N_STATS)
    dummy_seg = np.zeros((0, 9))
    dummy_ev = np.zeros((0, 4))
    counts = np.zeros(2, dtype=np.int64)
    cur = np.zeros(1)
    fe0, _ = periodic_drive(force, period, duty, p[P_TAU])
    start_jacobian(mode[1], jac)
    new_stats(stats, u[0])
    for k in range(n):
        new_stats(part, u[0])
        cur[0] = fe0
        status = advance_period(p, period, duty, force, u, mode, cur, 0.0, period, part, jac, dummy_seg, dummy_ev, counts)
        if status != OK:
            return status, 0.0
        merge_stats(stats, part)
        intermediate[k, 0] = u[0]
        intermediate[k, 1] = u[1]
        intermediate[k, 2] = u[3]
    z_out[0] = u[0]
    z_out[1] = u[1]
    z_out[2] = u[3]
    return OK, u[2]


@njit(cache=True)
def _spectral_radius(jac):
    ev = lapack.eigvals(jac.astype(np.complex128))
    rho = 0.0
    for v in ev:
        rho = max(rho, abs(v))
    return rho


@njit(cache=True, inline="always")
def _newton(p, period, duty, force, z_start, n, tol, z_fix, stats, jac, intermediate):
    """Newton on P^n(z) = z from z_start; returns (found, residual, displacement).

    Gives up as soon as an iteration fails to reduce the residual: the map is only
    piecewise smooth, and a stalled Newton iteration is cheaper to abandon than to
    continue.
    """
    z = z_start.copy()
    zn = np.empty(3)
    a = np.empty((3, 3))
    previous = np.inf
    for _ in range(NEWTON_ITERATIONS):
        status, dxc = run_periods(p, period, duty, force, z, n, zn, stats, jac, intermediate)
        if status != OK:
            return False, np.inf, 0.0
        res = distance(p, zn, z)
        if res < tol:
            z_fix[0], z_fix[1], z_fix[2] = z[0], z[1], z[2]
            return True, res, dxc
        if res >= previous:
            return False, res, 0.0
        previous = res
        for i in range(3):
            for j in range(3):
                a[i, j] = jac[i, j] - (1.0 if i == j else 0.0)
        rhs = z - zn
        if abs(lapack.det(a)) < 1e-300:
            return False, res, 0.0
        delta = lapack.solve(a, rhs)
        for i in range(3):
            z[i] += delta[i]
        if not (np.isfinite(z[0]) and np.isfinite(z[1]) and np.isfinite(z[2])):
            return False, np.inf, 0.0
    return False, np.inf, 0.0


@njit(cache=True, inline="always")
def _orbit_period(p, period, duty, force, n, tol, z_fix, res, stats, jac, intermediate):
    """Period of the orbit through a fixed point z_fix of P^n found with residual ``res``.

    ``intermediate`` holds the states after each of the n periods from z_fix.  The
    period is the smallest divisor d of n whose closure error is not ``separated``
    from ``res``; when that error is not yet below ``tol``, z_fix is corrected by
    Newton on P^d in place.  Returns (period, its closure error, whether it closed);
    ``stats``, ``jac`` and ``intermediate`` describe P^n only when the period is n.
    """
    for d in range(1, n):
        if n % d != 0:
            continue
        closure = distance(p, intermediate[d - 1], z_fix)
        if separated(p, closure, res, tol):
            continue
        if closure < tol:
            return d, closure, True
        corrected = np.empty(3)
        found, closure, _ = _newton(p, period, duty, force, z_fix, d, tol, corrected, stats, jac, intermediate)
        if found:
            z_fix[0], z_fix[1], z_fix[2] = corrected[0], corrected[1], corrected[2]
        return d, closure, found
    return n, res, True


@njit(cache=True)
def _write(out, z, xc, dxc, mult, periods, residual, stats, rho):
    """Write an orbit's results into ``out``, all but O_CONVERGED, O_NEWTON and O_STATUS."""
    out[O_XR], out[O_VR], out[O_VC] = z[0], z[1], z[2]
    out[O_XC] = xc
    out[O_DXC] = dxc
    out[O_MULT] = mult
    out[O_PERIODS] = periods
    out[O_RESIDUAL] = residual
    out[O_FMAX] = stats[S_FMAX]
    out[O_XRMIN] = stats[S_XRMIN]
    out[O_XRMAX] = stats[S_XRMAX]
    out[O_TK1] = stats[S_TK1]
    out[O_TK2] = stats[S_TK2]
    out[O_TSTICK] = stats[S_TSTICK]
    out[O_RHO] = rho


@njit(cache=True, inline="always")
def _measure_orbit(p, period, duty, force, z, n, xc, periods, residual, out, max_mult):
    """Write the results for the orbit of n periods starting at z (capsule at xc), all but
    O_CONVERGED and O_NEWTON."""
    stats = np.zeros(N_STATS)
    jac = np.eye(3)
    z_end = np.zeros(3)
    intermediate = np.zeros((max(n, max_mult), 3))
    status, dxc = run_periods(p, period, duty, force, z, n, z_end, stats, jac, intermediate)
    rho = _spectral_radius(jac)
    _write(out, z, xc, dxc, n, periods, residual, stats, rho)
    out[O_STATUS] = status


@njit(cache=True, nogil=True, locals={"best_n": int64})
def find_orbit(p, period, duty, force, u0, max_periods, tol, max_mult, accelerate, out):
    """Steady orbit reached from u0 = (Xr, Vr, Xc, Vc) at phase 0; results into ``out`` (see O_*).

    Plain iteration stops at the smallest n <= max_mult with |z_k - z_{k-n}| < tol
    (scaled max-norm) while every shorter closure error is ``separated`` from it.
    With ``accelerate``, Newton on P^n is tried once the iterates are within
    NEWTON_ATTEMPT_BELOW of closing, every NEWTON_WARMUP periods; the orbit's
    period is then the smallest divisor of n whose closure is not separated from
    Newton's residual (``_orbit_period``), and an unstable fixed point makes later
    attempts look for twice its period.  The measures come from one final pass
    over the orbit.
    """
    hsize = max_mult + 1
    hist_z = np.zeros((hsize, 3))
    hist_xc = np.zeros(hsize)
    u = u0.copy()
    mode = np.zeros(2, dtype=np.int64)
    initial_mode(p, u, mode)
    hist_z[0, 0], hist_z[0, 1], hist_z[0, 2] = u[0], u[1], u[3]
    hist_xc[0] = u[2]
    no_stats = np.zeros(0)
    no_jac = np.zeros((0, 0))
    jac = np.eye(3)
    dummy_seg = np.zeros((0, 9))
    dummy_ev = np.zeros((0, 4))
    counts = np.zeros(2, dtype=np.int64)
    cur = np.zeros(1)
    fe0, _ = periodic_drive(force, period, duty, p[P_TAU])
    z_fix = np.zeros(3)
    orbit_stats = np.zeros(N_STATS)
    intermediate = np.zeros((max_mult, 3))
    next_attempt = NEWTON_WARMUP
    min_n = 1
    out[:] = 0.0
    best_n = 1
    best_r = np.inf
    for k in range(1, max_periods + 1):
        cur[0] = fe0
        status = advance_period(
            p, period, duty, force, u, mode, cur, 0.0, period, no_stats, no_jac, dummy_seg, dummy_ev, counts
        )
        if status != OK:
            out[O_STATUS] = status
            out[O_PERIODS] = k
            return
        slot = k % hsize
        hist_z[slot, 0], hist_z[slot, 1], hist_z[slot, 2] = u[0], u[1], u[3]
        hist_xc[slot] = u[2]
        best_n = 1
        best_r = np.inf
        smallest_shorter = np.inf
        for n in range(1, min(max_mult, k) + 1):
            r = distance(p, hist_z[slot], hist_z[(k - n) % hsize])
            if r < tol and separated(p, smallest_shorter, r, tol):
                start = (k - n) % hsize
                _measure_orbit(p, period, duty, force, hist_z[start], n, hist_xc[start], k, r, out, max_mult)
                out[O_CONVERGED] = 1.0
                return
            if r < 0.1 * best_r:
                best_n, best_r = n, r
            smallest_shorter = min(smallest_shorter, r)
        if accelerate and k >= next_attempt and best_r < NEWTON_ATTEMPT_BELOW:
            n = max(best_n, min_n)
            found, res, dxc = _newton(p, period, duty, force, hist_z[slot], n, tol, z_fix, orbit_stats, jac, intermediate)
            if found:
                mult, res, found = _orbit_period(
                    p, period, duty, force, n, tol, z_fix, res, orbit_stats, jac, intermediate
                )
            if found:
                if mult != n:
                    _measure_orbit(p, period, duty, force, z_fix, mult, u[2], k, res, out, max_mult)
                    rho = out[O_RHO]
                else:
                    rho = _spectral_radius(jac)
                    _write(out, z_fix, u[2], dxc, mult, k, res, orbit_stats, rho)
                out[O_CONVERGED] = 1.0
                out[O_NEWTON] = 1.0
                # the iterates approach the orbit over its period or over the n periods
                # Newton solved (a transient alternating between two sides of a period-d
                # orbit approaches it only every n periods)
                d_now = distance(p, hist_z[slot], z_fix)
                d_before = max(
                    distance(p, hist_z[(k - mult) % hsize], z_fix), distance(p, hist_z[(k - n) % hsize], z_fix)
                )
                if rho < 1.0 and d_now <= d_before:
                    return
                out[:] = 0.0
                if rho >= 1.0 and 2 * mult <= max_mult:
                    # an unstable period-n orbit: the attractor has a longer period
                    min_n = 2 * mult
            next_attempt = k + NEWTON_WARMUP
    start = (max_periods - best_n) % hsize
    _measure_orbit(p, period, duty, force, hist_z[start], best_n, hist_xc[start], max_periods, best_r, out, max_mult)
    out[O_CONVERGED] = 0.0
    out[O_NEWTON] = 0.0

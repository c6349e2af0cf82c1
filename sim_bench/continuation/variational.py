"""Exact sensitivities of the n-period stroboscopic map of the capsule model.

The flow is advanced by the model's event-driven kernel (``advance_period``),
which records every segment (start time, state, mode).  This module walks the
recorded segments and composes, in closed form,

* the flow Jacobian of each mode (the flow is affine in the state),
* the derivative with respect to the forcing amplitude (affine in it too),
* the saltation matrix at every slip -> stick or slip-reversal event
  (the vector field is continuous across contact and stick -> slip switches),
* the jump terms of the forcing switches at t = jT + DT and t = jT, whose times
  move with T and D, and the end-time term of the map at t = nT.

Under the RL excitation (tau > 0) Fe is continuous at the switches, so they carry
no jump; instead Fe(t) = Fe_inf + A exp(-(t - t_phase) / tau) inside each phase
depends on (T, D, P_d) through Fe_inf, the phase's start time t_phase and its
start value A (from the periodic current, ``modes.periodic_drive``, and its
derivatives).  Each parameter's dFe/dtheta is again constant plus exp(-t/tau)
inside a segment, and its effect on the state is the mode's closed-form response
to that forcing from rest.

State ``u = (Xr, Vr, Xc, Vc)`` [m, m/s, m, m/s]; the map acts on the reduced
state ``z = (Xr, Vr, Vc)``.  Sensitivity columns: z0 (three), then the
parameters ``(T, D, P_d)`` [s, -, N].
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim_bench.model.modes import (
    P_MM,
    P_MTOT,
    P_TAU,
    STICK,
    capsule_acceleration,
    flow_jacobian,
    periodic_drive,
    periodic_drive_derivatives,
    propagate,
    propagate_drive,
    relative_acceleration,
    saltation_matrix,
    start_jacobian,
)
from sim_bench.model.stepper import (
    N_STATS,
    OK,
    advance_period,
    initial_mode,
    new_stats,
)
from sim_bench.model.stroboscopic import merge_stats

# sensitivity columns
C_XR, C_VR, C_VC, C_PERIOD, C_DUTY, C_FORCE = range(6)
N_COLUMNS = 6
# rows of the full state u
R_XR, R_VR, R_XC, R_VC = range(4)

BUFFER_TOO_SMALL = 100


@njit(cache=True)
def _mode_jacobian(p, contact, slip, fe, dt, jac3, jac4):
    """4x4 flow Jacobian d u(dt) / d u(0) of one mode, u = (Xr, Vr, Xc, Vc)."""
    flow_jacobian(p, contact, slip, fe, dt, jac3)
    # jac3 is ordered (Xr, Vr, Vc)
    for i in range(4):
        for j in range(4):
            jac4[i, j] = 0.0
    idx = (R_XR, R_VR, R_VC)
    for a in range(3):
        for b in range(3):
            jac4[idx[a], idx[b]] = jac3[a, b]
    jac4[R_XC, R_XC] = 1.0
    if slip != STICK:
        ratio = p[P_MM] / p[P_MTOT]
        jac4[R_XC, R_XR] = ratio * (1.0 - jac3[0, 0])
        jac4[R_XC, R_VR] = ratio * (dt - jac3[0, 1])
        jac4[R_XC, R_VC] = dt


@njit(cache=True)
def _left_multiply(a, m, tmp):
    """m <- a @ m for a 4x4 ``a`` and a 4 x N_COLUMNS ``m``."""
    for i in range(4):
        for j in range(N_COLUMNS):
            s = 0.0
            for k in range(4):
                s += a[i, k] * m[k, j]
            tmp[i, j] = s
    for i in range(4):
        for j in range(N_COLUMNS):
            m[i, j] = tmp[i, j]


@njit(cache=True)
def _field(p, contact, slip, fe, u, out):
    """du/dt of the full state in a mode."""
    out[R_XR] = u[1]
    out[R_VR] = relative_acceleration(p, contact, slip, fe, u[0], u[1])
    out[R_XC] = u[3]
    out[R_VC] = capsule_acceleration(p, contact, slip, u[0], u[1])


@njit(cache=True)
def run_map(p, period, duty, force, z0, n, segments, events, counts, stats, sens, u_end):
    """P^n(z0) with its exact sensitivities.

    Records segments and events into the given buffers (``counts`` =
    [n_segments, n_events]); returns BUFFER_TOO_SMALL when they overflow (retry
    with larger ones), the kernel status otherwise.  On return ``u_end`` holds
    (Xr, Vr, Xc, Vc) at t = nT with Xc(0) = 0, ``stats`` the orbit statistics,
    ``sens`` (4 x 6) = d u_end / d (z0, T, D, P_d).
    """
    u = np.array([z0[0], z0[1], 0.0, z0[2]])
    mode = np.zeros(2, dtype=np.int64)
    initial_mode(p, u, mode)
    start_slip = mode[1]
    part = np.zeros(N_STATS)
    no_jac = np.zeros((0, 0))
    counts[0] = 0
    counts[1] = 0
    tau = p[P_TAU]
    fe0, fe1 = periodic_drive(force, period, duty, tau)
    cur = np.zeros(1)
    new_stats(stats, u[0])
    for k in range(n):
        new_stats(part, u[0])
        cur[0] = fe0
        status = advance_period(
            p, period, duty, force, u, mode, cur, k * period, period, part, no_jac, segments, events, counts
        )
        if status != OK:
            return status
        if counts[0] > segments.shape[0] or counts[1] > events.shape[0]:
            return BUFFER_TOO_SMALL
        merge_stats(stats, part)
    for i in range(4):
        u_end[i] = u[i]

    jac3 = np.empty((3, 3))
    # initial sensitivity of (Xr, Vr, Vc) to z0 (a stuck start turns dVc into dVr), none to Xc or (T, D, P_d)
    start_jacobian(start_slip, jac3)
    for i in range(4):
        for j in range(N_COLUMNS):
            sens[i, j] = 0.0
    idx = (R_XR, R_VR, R_VC)
    cols = (C_XR, C_VR, C_VC)
    for a in range(3):
        for b in range(3):
            sens[idx[a], cols[b]] = jac3[a, b]

    jac4 = np.empty((4, 4))
    salt3 = np.empty((3, 3))
    salt4 = np.empty((4, 4))
    tmp = np.empty((4, N_COLUMNS))
    zero = np.zeros(4)
    one_n = np.empty(4)
    zero_n = np.empty(4)
    field = np.empty(4)
    n_seg = counts[0]
    t_end = n * period
    rl = tau > 0.0
    drive = np.zeros((2, 3))
    periodic_drive_derivatives(force, period, duty, tau, drive)
    forced = np.empty(4)
    for s in range(n_seg):
        t_start = segments[s, 0]
        contact = int(segments[s, 5])
        slip = int(segments[s, 6])
        forcing = int(segments[s, 7])
        fe = force if forcing == 1 else 0.0
        t_stop = segments[s + 1, 0] if s + 1 < n_seg else t_end
        dt = t_stop - t_start
        if dt < 0.0:
            dt = 0.0
        _mode_jacobian(p, contact, slip, fe, dt, jac3, jac4)
        _left_multiply(jac4, sens, tmp)
        if rl:
            # Fe = fe + a exp(-(t - t_phase) / tau) in this phase of period j
            if forcing == 1:
                j = np.floor((t_start - 0.5 * duty * period) / period + 0.5)
                t_phase = j * period
                a = fe0 - force
                d_a = (drive[0, 0], drive[0, 1], drive[0, 2] - 1.0)
                d_phase = (j, 0.0, 0.0)
            else:
                j = np.floor((t_start - 0.5 * (1.0 + duty) * period) / period + 0.5)
                t_phase = (j + duty) * period
                a = fe1
                d_a = (drive[1, 0], drive[1, 1], drive[1, 2])
                d_phase = (j + duty, period, 0.0)
            decay = np.exp(-(t_start - t_phase) / tau)
            propagate(p, contact, slip, 0.0, zero, dt, zero_n)
            for c in range(3):
                d_const = 1.0 if (c == 2 and forcing == 1) else 0.0
                d_amp = (d_a[c] + a * d_phase[c] / tau) * decay
                if d_const == 0.0 and d_amp == 0.0:
                    continue
                propagate_drive(p, contact, slip, d_const, d_amp, zero, dt, forced)
                for i in range(4):
                    sens[i, C_PERIOD + c] += forced[i] - zero_n[i]
        elif forcing == 1:
            propagate(p, contact, slip, 1.0, zero, dt, one_n)
            propagate(p, contact, slip, 0.0, zero, dt, zero_n)
            for i in range(4):
                sens[i, C_FORCE] += one_n[i] - zero_n[i]
        if s + 1 < n_seg:
            next_slip = int(segments[s + 1, 6])
            next_forcing = int(segments[s + 1, 7])
            if slip != STICK and next_slip != slip:
                fe_event = segments[s + 1, 8] if rl else fe
                saltation_matrix(p, contact, slip, next_slip, fe_event, segments[s + 1, 1], segments[s + 1, 2], salt3)
                idx = (R_XR, R_VR, R_VC)
                for i in range(4):
                    for j in range(4):
                        salt4[i, j] = 1.0 if i == j else 0.0
                for a in range(3):
                    for b in range(3):
                        salt4[idx[a], idx[b]] = salt3[a, b]
                _left_multiply(salt4, sens, tmp)
            if next_forcing != forcing and not rl:
                # the switch instant tau moves with (T, D); the state after it
                # gains (f_before - f_after) dtau = +-(P_d / Mm) e_Vr dtau
                j_period = np.floor(t_stop / period + 0.5) if forcing == 0 else np.floor(t_stop / period)
                jump = force / p[P_MM] if forcing == 1 else -force / p[P_MM]
                if forcing == 1:
                    sens[R_VR, C_PERIOD] += jump * (j_period + duty)
                    sens[R_VR, C_DUTY] += jump * period
                else:
                    sens[R_VR, C_PERIOD] += jump * j_period
    # the map is read at t = nT, which moves with T
    last = n_seg - 1
    _field(p, int(segments[last, 5]), int(segments[last, 6]), fe0 if rl else 0.0, u_end, field)
    for i in range(4):
        sens[i, C_PERIOD] += field[i] * n
    return OK

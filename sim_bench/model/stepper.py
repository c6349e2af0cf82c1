"""Event-driven advance of the capsule model over one forcing period.

``advance_period`` is the one kernel everything else is built on: it moves the
state ``u = (Xr, Vr, Xc, Vc)`` from the start of a period (phase 0, forcing
switching on) to its end or to an earlier stop phase, mode by mode, locating
every mode switch on the closed form.  It optionally accumulates per-period
solution measures, the monodromy matrix of the reduced state (Xr, Vr, Vc) with
saltation matrices at stick and reversal events, and records segments and events.

Under the RL excitation (``P_TAU`` > 0) the excitation force Fe is part of the
state: ``advance_period`` takes it at phase 0 and returns it at the stop phase in
``cur``.  Fe is continuous at the forcing edges; within a phase it relaxes
exponentially towards P_d (on) or 0 (off).
"""

from __future__ import annotations

import math

import numpy as np
from numba import int64, njit

from sim_bench.model.events import (
    NO_EVENT,
    extremes_rl,
    first_violation_affine,
    first_violation_linear,
    first_violation_rl,
    next_zero,
)
from sim_bench.model.modes import (
    BACKWARD,
    CK1,
    CK2,
    FORWARD,
    NC,
    P_C,
    P_G1,
    P_G2,
    P_MM,
    P_MTOT,
    P_PF,
    P_TAU,
    P_TOL_F,
    P_TOL_V,
    P_TOL_X,
    STICK,
    flow_jacobian,
    homogeneous,
    interaction_force,
    mode_code,
    mode_coefficients,
    propagate_drive,
    rl_coefficients,
    saltation_matrix,
    slip_sign,
)

# event kinds recorded in the event list
EV_FORCING_OFF, EV_FORCING_ON = 0, 1
EV_K1_BEGIN, EV_K1_END, EV_K2_BEGIN, EV_K2_END = 2, 3, 4, 5
EV_SLIP_FORWARD, EV_SLIP_BACKWARD, EV_STICK, EV_REVERSAL = 6, 7, 8, 9
EVENT_NAMES = (
    "forcing_off",
    "forcing_on",
    "k1_contact_begin",
    "k1_contact_end",
    "k2_contact_begin",
    "k2_contact_end",
    "slip_forward",
    "slip_backward",
    "stick",
    "reversal",
)

# per-period statistics
S_FMAX, S_XRMIN, S_XRMAX, S_TK1, S_TK2, S_TSTICK = range(6)
N_STATS = 6

# kernel status
OK, TOO_MANY_EVENTS = 0, 1
MAX_ZERO_LENGTH_EVENTS = 64
MAX_SEGMENTS_PER_PERIOD = 100_000

SEGMENT_COLUMNS = 9  # t, Xr, Vr, Xc, Vc, contact, slip, forcing, Fe [N] at the segment start
EVENT_COLUMNS = 4  # t, kind, mode before, mode after


@njit(cache=True)
def classify(p, xr, vr, vc):
    """Mode (contact, slip) of a state per eqs. (7)-(9); boundary states leave the constraint."""
    if xr > p[P_G1]:
        contact = CK1
    elif xr < -p[P_G2]:
        contact = CK2
    else:
        contact = NC
    if vc > 0.0:
        slip = FORWARD
    elif vc < 0.0:
        slip = BACKWARD
    else:
        fmc = interaction_force(p, contact, xr, vr)
        if fmc > p[P_PF]:
            slip = FORWARD
        elif fmc < -p[P_PF]:
            slip = BACKWARD
        else:
            slip = STICK
    return contact, slip


@njit(cache=True)
def new_stats(stats, xr):
    """Reset per-period statistics before a period starting at relative displacement xr."""
    stats[S_FMAX] = 0.0
    stats[S_XRMIN] = xr
    stats[S_XRMAX] = xr
    stats[S_TK1] = 0.0
    stats[S_TK2] = 0.0
    stats[S_TSTICK] = 0.0


@njit(cache=True)
def _segment_stats(p, contact, slip, z0, dz0, xeq, stiffness, offset, alpha, w0sq, dt, stats):
    """Fold one segment of length dt into max|fmc|, min/max Xr and the time in each regime."""
    ddz0 = -2.0 * alpha * dz0 - w0sq * z0
    c = p[P_C]
    f_eq = stiffness * xeq + offset
    wf0 = stiffness * z0 + c * dz0
    dwf0 = stiffness * dz0 + c * ddz0
    ddwf0 = -2.0 * alpha * dwf0 - w0sq * wf0
    t = 0.0
    while True:
        w, _ = homogeneous(wf0, dwf0, t, alpha, w0sq)
        f = abs(f_eq + w)
        if f > stats[S_FMAX]:
            stats[S_FMAX] = f
        if t >= dt:
            break
        t = min(next_zero(dwf0, ddwf0, t, alpha, w0sq), dt)
    t = 0.0
    while True:
        z, _ = homogeneous(z0, dz0, t, alpha, w0sq)
        x = xeq + z
        if x < stats[S_XRMIN]:
            stats[S_XRMIN] = x
        if x > stats[S_XRMAX]:
            stats[S_XRMAX] = x
        if t >= dt:
            break
        t = min(next_zero(dz0, ddz0, t, alpha, w0sq), dt)
    if contact == CK1:
        stats[S_TK1] += dt
    elif contact == CK2:
        stats[S_TK2] += dt
    if slip == STICK:
        stats[S_TSTICK] += dt


@njit(cache=True)
def _record_event(events, counts, t, kind, before, after):
    n = counts[1]
    if n < events.shape[0]:
        events[n, 0] = t
        events[n, 1] = kind
        events[n, 2] = before
        events[n, 3] = after
    counts[1] = n + 1


@njit(cache=True)
def _record_segment(segments, counts, t, u, contact, slip, forcing, fe):
    n = counts[0]
    if n < segments.shape[0]:
        segments[n, 8] = fe
        segments[n, 0] = t
        segments[n, 1] = u[0]
        segments[n, 2] = u[1]
        segments[n, 3] = u[2]
        segments[n, 4] = u[3]
        segments[n, 5] = contact
        segments[n, 6] = slip
        segments[n, 7] = forcing
    counts[0] = n + 1


@njit(cache=True)
def _rl_terms(p, contact, slip, fe, amp, u):
    """Closed-form pieces of a mode under Fe(t) = fe + amp exp(-t / tau): Xr - Xr_eq is
    the homogeneous h (h0, dh0 at t = 0) plus (b0 + b1 psi(t)) exp(-lam t)
    (``modes.rl_particular``); its derivative's exponential part has the coefficients
    (b1 - lam b0, b1 (delta - lam))."""
    stiffness, offset, xeq, alpha, w0sq, rate = mode_coefficients(p, contact, slip, fe)
    lam, b0, b1, delta = rl_coefficients(p, alpha, w0sq, amp)
    h0 = u[0] - xeq - b0
    dh0 = u[1] + lam * b0 - b1
    return stiffness, offset, xeq, alpha, w0sq, rate, lam, b0, b1, delta, h0, dh0


@njit(cache=True)
def _next_event_rl(p, contact, slip, fe, amp, u, dt_max):
    """(time, which) of the first mode switch within dt_max under the RL excitation; which as in
    ``advance_period`` (-1: none)."""
    stiffness, offset, xeq, alpha, w0sq, rate, lam, b0, b1, delta, h0, dh0 = _rl_terms(p, contact, slip, fe, amp, u)
    ddh0 = -2.0 * alpha * dh0 - w0sq * h0
    c0, c1 = b1 - lam * b0, b1 * (delta - lam)
    tol_x = p[P_TOL_X]
    best = dt_max
    which = -1
    if contact == NC:
        lo, hi = first_violation_rl(p[P_G1] - xeq + tol_x, 0.0, -h0, -dh0, -b0, -b1, lam, delta, best, alpha, w0sq)
        if hi != NO_EVENT:
            best, which = hi, 0
        lo, hi = first_violation_rl(xeq + p[P_G2] + tol_x, 0.0, h0, dh0, b0, b1, lam, delta, best, alpha, w0sq)
        if hi != NO_EVENT and (hi < best or which == -1):
            best, which = hi, 1
    elif contact == CK1:
        lo, hi = first_violation_rl(xeq - p[P_G1] + tol_x, 0.0, h0, dh0, b0, b1, lam, delta, best, alpha, w0sq)
        if hi != NO_EVENT:
            best, which = hi, 0
    else:
        lo, hi = first_violation_rl(-xeq - p[P_G2] + tol_x, 0.0, -h0, -dh0, -b0, -b1, lam, delta, best, alpha, w0sq)
        if hi != NO_EVENT:
            best, which = hi, 0
    pf = p[P_PF]
    if slip == STICK:
        c = p[P_C]
        tol_f = p[P_TOL_F]
        f_eq = stiffness * xeq + offset
        wf0 = stiffness * h0 + c * dh0
        dwf0 = stiffness * dh0 + c * ddh0
        fb0 = stiffness * b0 + c * c0
        fb1 = stiffness * b1 + c * c1
        lo, hi = first_violation_rl(pf - f_eq + tol_f, 0.0, -wf0, -dwf0, -fb0, -fb1, lam, delta, best, alpha, w0sq)
        if hi != NO_EVENT and (hi < best or which == -1):
            best, which = hi, 2
        lo, hi = first_violation_rl(f_eq + pf + tol_f, 0.0, wf0, dwf0, fb0, fb1, lam, delta, best, alpha, w0sq)
        if hi != NO_EVENT and (hi < best or which == -1):
            best, which = hi, 3
    else:
        mm, mtot, tau = p[P_MM], p[P_MTOT], p[P_TAU]
        s = slip_sign(slip)
        momentum = mtot * u[3] + mm * u[1]
        ratio = s * mm / mtot
        l0 = s * (momentum + amp * tau) / mtot + p[P_TOL_V]
        vb0 = -s * amp * tau / mtot - ratio * c0
        vb1 = -ratio * c1
        lo, hi = first_violation_rl(
            l0, s * rate / mtot, -ratio * dh0, -ratio * ddh0, vb0, vb1, lam, delta, best, alpha, w0sq
        )
        if hi != NO_EVENT and (hi < best or which == -1):
            best, which = hi, 2
    return best, which


@njit(cache=True)
def _segment_stats_rl(p, contact, slip, fe, amp, u, dt, stats):
    """``_segment_stats`` under the RL excitation."""
    stiffness, offset, xeq, alpha, w0sq, rate, lam, b0, b1, delta, h0, dh0 = _rl_terms(p, contact, slip, fe, amp, u)
    ddh0 = -2.0 * alpha * dh0 - w0sq * h0
    c = p[P_C]
    f_eq = stiffness * xeq + offset
    low, high = extremes_rl(
        f_eq,
        stiffness * h0 + c * dh0,
        stiffness * dh0 + c * ddh0,
        stiffness * b0 + c * (b1 - lam * b0),
        stiffness * b1 + c * b1 * (delta - lam),
        lam,
        delta,
        dt,
        alpha,
        w0sq,
        math.inf,
        -math.inf,
    )
    stats[S_FMAX] = max(stats[S_FMAX], max(-low, high))
    low, high = extremes_rl(xeq, h0, dh0, b0, b1, lam, delta, dt, alpha, w0sq, stats[S_XRMIN], stats[S_XRMAX])
    stats[S_XRMIN] = low
    stats[S_XRMAX] = high
    if contact == CK1:
        stats[S_TK1] += dt
    elif contact == CK2:
        stats[S_TK2] += dt
    if slip == STICK:
        stats[S_TSTICK] += dt


@njit(cache=True)
def _matmul_into(a, b, tmp):
    """b <- a @ b for 3x3 matrices."""
    for i in range(3):
        for j in range(3):
            tmp[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    for i in range(3):
        for j in range(3):
            b[i, j] = tmp[i, j]


@njit(cache=True, nogil=True, locals={"kind": int64})
def advance_period(p, period, duty, force, u, mode, cur, t0, phase_stop, stats, jac, segments, events, counts):
    """Advance ``u`` in place from phase 0 of a period starting at time t0 to phase ``phase_stop``.

    p: packed parameters; period [s], duty [-], force [N]; u = (Xr, Vr, Xc, Vc);
    mode = int array (contact, slip), updated in place; phase_stop <= period [s].
    cur: one-element array, the excitation force Fe [N] at phase 0 in and at phase_stop
    out (read and written only under the RL excitation, p[P_TAU] > 0).
    stats: per-period statistics, folded in (reset them with ``new_stats``); an empty
    array keeps none.
    jac: 3x3 monodromy of (Xr, Vr, Vc), left-multiplied; an empty (0 x 0) array skips it.
    segments, events: when they have rows, segments (start time, state, mode) and events
    are appended to them at ``counts = [n_segments, n_events]``; counts grow past the
    array sizes when they overflow (the caller retries with larger arrays); empty
    arrays record nothing.
    Returns OK, or TOO_MANY_EVENTS when events chatter without time advancing.
    """
    tol_x, tol_v, tol_f = p[P_TOL_X], p[P_TOL_V], p[P_TOL_F]
    mm, mtot, pf = p[P_MM], p[P_MTOT], p[P_PF]
    want_jac = jac.shape[0] > 0
    record = segments.shape[0] > 0
    seg_jac = np.empty((3, 3))
    tmp = np.empty((3, 3))
    nxt = np.empty(4)
    on_end = duty * period
    zero_length = 0
    segments_done = 0
    tau = p[P_TAU]
    rl = tau > 0.0
    fe_now = cur[0] if rl else 0.0
    for forcing in (1, 0):
        phase_start = 0.0 if forcing == 1 else on_end
        natural_end = on_end if forcing == 1 else period
        phase_end = natural_end if natural_end < phase_stop else phase_stop
        if forcing == 0 and phase_end <= phase_start:
            break
        fe = force if forcing == 1 else 0.0
        amp_phase = fe_now - fe
        t = phase_start
        while True:
            contact, slip = mode[0], mode[1]
            dt_max = phase_end - t
            if dt_max <= 0.0:
                break
            amp = amp_phase * math.exp(-(t - phase_start) / tau) if rl else 0.0
            if amp != 0.0:
                dt, which = _next_event_rl(p, contact, slip, fe, amp, u, dt_max)
                if record:
                    _record_segment(segments, counts, t0 + t, u, contact, slip, forcing, fe + amp)
                if stats.shape[0] > 0:
                    _segment_stats_rl(p, contact, slip, fe, amp, u, dt, stats)
                fe_event = fe + amp * math.exp(-dt / tau)
            else:
                fe_event = fe
                stiffness, offset, xeq, alpha, w0sq, rate = mode_coefficients(p, contact, slip, fe)
                z0 = u[0] - xeq
                dz0 = u[1]
                ddz0 = -2.0 * alpha * dz0 - w0sq * z0
                best = dt_max
                which = -1
                # contact surfaces
                if contact == NC:
                    lo, hi = first_violation_affine(p[P_G1] - xeq + tol_x, -z0, -dz0, best, alpha, w0sq)
                    if hi != NO_EVENT:
                        best, which = hi, 0
                    lo, hi = first_violation_affine(xeq + p[P_G2] + tol_x, z0, dz0, best, alpha, w0sq)
                    if hi != NO_EVENT and (hi < best or which == -1):
                        best, which = hi, 1
                elif contact == CK1:
                    lo, hi = first_violation_affine(xeq - p[P_G1] + tol_x, z0, dz0, best, alpha, w0sq)
                    if hi != NO_EVENT:
                        best, which = hi, 0
                else:
                    lo, hi = first_violation_affine(-xeq - p[P_G2] + tol_x, -z0, -dz0, best, alpha, w0sq)
                    if hi != NO_EVENT:
                        best, which = hi, 0
                # stick limits or capsule velocity
                if slip == STICK:
                    f_eq = stiffness * xeq + offset
                    wf0 = stiffness * z0 + p[P_C] * dz0
                    dwf0 = stiffness * dz0 + p[P_C] * ddz0
                    lo, hi = first_violation_affine(pf - f_eq + tol_f, -wf0, -dwf0, best, alpha, w0sq)
                    if hi != NO_EVENT and (hi < best or which == -1):
                        best, which = hi, 2
                    lo, hi = first_violation_affine(f_eq + pf + tol_f, wf0, dwf0, best, alpha, w0sq)
                    if hi != NO_EVENT and (hi < best or which == -1):
                        best, which = hi, 3
                else:
                    s = slip_sign(slip)
                    momentum = mtot * u[3] + mm * u[1]
                    ratio = s * mm / mtot
                    lo, hi = first_violation_linear(
                        s * momentum / mtot + tol_v, s * rate / mtot, -ratio * dz0, -ratio * ddz0, best, alpha, w0sq
                    )
                    if hi != NO_EVENT and (hi < best or which == -1):
                        best, which = hi, 2
                dt = best
                if record:
                    _record_segment(segments, counts, t0 + t, u, contact, slip, forcing, fe)
                if stats.shape[0] > 0:
                    _segment_stats(p, contact, slip, z0, dz0, xeq, stiffness, offset, alpha, w0sq, dt, stats)
            if want_jac:
                flow_jacobian(p, contact, slip, fe, dt, seg_jac)
                _matmul_into(seg_jac, jac, tmp)
            propagate_drive(p, contact, slip, fe, amp, u, dt, nxt)
            for i in range(4):
                u[i] = nxt[i]
            t += dt
            if dt == 0.0:
                zero_length += 1
                if zero_length > MAX_ZERO_LENGTH_EVENTS:
                    return TOO_MANY_EVENTS
            else:
                zero_length = 0
            segments_done += 1
            if segments_done > MAX_SEGMENTS_PER_PERIOD:
                return TOO_MANY_EVENTS
            if which == -1:
                break
            before = mode_code(contact, slip, forcing)
            if which <= 1:
                if contact == NC:
                    mode[0] = CK1 if which == 0 else CK2
                    kind = EV_K1_BEGIN if which == 0 else EV_K2_BEGIN
                else:
                    kind = EV_K1_END if contact == CK1 else EV_K2_END
                    mode[0] = NC
            elif slip == STICK:
                mode[1] = FORWARD if which == 2 else BACKWARD
                kind = EV_SLIP_FORWARD if which == 2 else EV_SLIP_BACKWARD
            else:
                u[3] = 0.0
                fmc = interaction_force(p, contact, u[0], u[1])
                if fmc > pf:
                    new_slip = FORWARD
                elif fmc < -pf:
                    new_slip = BACKWARD
                else:
                    new_slip = STICK
                kind = EV_STICK if new_slip == STICK else EV_REVERSAL
                if want_jac:
                    saltation_matrix(p, contact, slip, new_slip, fe_event, u[0], u[1], seg_jac)
                    _matmul_into(seg_jac, jac, tmp)
                mode[1] = new_slip
            if record:
                _record_event(events, counts, t0 + t, kind, before, mode_code(mode[0], mode[1], forcing))
        if record and natural_end <= phase_stop:
            code = mode_code(mode[0], mode[1], forcing)
            kind = EV_FORCING_OFF if forcing == 1 else EV_FORCING_ON
            _record_event(events, counts, t0 + phase_end, kind, code, code - 1 if forcing == 1 else code + 1)
        if rl:
            fe_now = fe + amp_phase * math.exp(-(phase_end - phase_start) / tau)
    if rl:
        cur[0] = fe_now
    return OK


@njit(cache=True, nogil=True)
def initial_mode(p, u, mode):
    """Set ``mode`` from the state ``u`` (eqs. 7-9)."""
    contact, slip = classify(p, u[0], u[1], u[3])
    mode[0] = contact
    mode[1] = slip


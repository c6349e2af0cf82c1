"""Operating modes of the capsule model and their closed-form propagation.

State vector used by every kernel: ``u = (Xr, Vr, Xc, Vc)`` in SI units
(relative displacement Xr = Xm - Xc [m], relative velocity Vr = Vm - Vc [m/s],
capsule displacement Xc [m], capsule velocity Vc [m/s]).  The magnet follows as
Xm = Xc + Xr, Vm = Vc + Vr.  The reduced state of the stroboscopic map is
``z = (Xr, Vr, Vc)``; Xc is cyclic (nothing depends on it).

A mode is the triple (contact, slip, forcing) of the paper's Table 1:
contact 0 = NC, 1 = Ck1, 2 = Ck2; slip 0 = Vc0 (capsule stuck), 1 = Vcp (sliding
forward), 2 = Vcn (sliding backward); forcing 0 = OFF, 1 = ON.  Its integer code
``6 * contact + 2 * slip + forcing`` is the row of Table 1 (0-based).

Inside a mode Xr obeys ``m_eff Xr'' + c Xr' + K Xr = F_eff`` with constant
coefficients:

* stuck capsule: ``m_eff = Mm`` and ``F_eff = Fe - b``;
* sliding with sign s: ``m_eff = Mm Mc / (Mm + Mc)`` and
  ``F_eff = m_eff (Fe / Mm + s Pf / Mc) - b``;

where ``K = k + H1 k1 + H2 k2`` and ``b = -H1 k1 G1 + H2 k2 G2`` so that
``fmc = K Xr + c Vr + b``.  Xr - Xr_eq is a homogeneous damped oscillation.
While sliding, total momentum grows at the constant rate ``Fe - s Pf``, which
gives Vc and Xc in closed form; while stuck Vc = 0 and Xc is constant.

With a coil time constant tau > 0 (``P_TAU``) the excitation is the RL current's
force: inside a segment ``Fe(t) = Fe_inf + A exp(-t / tau)`` (Fe_inf = P_d or 0,
A = Fe(0) - Fe_inf).  Both modes then see ``A exp(-lam t) / Mm`` (lam = 1/tau) on the
right of the Xr equation, whose particular solution is written
``(B0 + B1 psi(t)) exp(-lam t)`` with ``psi(t) = expm1(delta t) / delta`` (t for
delta = 0): B1 = 0 usually; in an over-damped mode whose eigenvalue r1 is near
-lam, B0 = 0, delta = lam + r1 and B1 = -accel / (lam + r2), which stays finite
through the resonance r1 = -lam where psi = t (``rl_particular``).  The momentum
gains ``A tau (1 - e^{-t/tau})``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_bench.params import ModelParams

# indices into the packed parameter vector
P_MM, P_MC, P_G1, P_G2, P_K, P_K1, P_K2, P_C, P_PF, P_MTOT, P_MRED = range(11)
P_TOL_X, P_TOL_V, P_TOL_F, P_XSCALE, P_VSCALE = range(11, 16)
P_TAU = 16
N_PACKED = 17

RESONANCE = 1e-8
"""relative size put in place of a characteristic polynomial that vanishes exactly at -1/tau
in a mode that is not over-damped (critical damping at lam = alpha)"""

NC, CK1, CK2 = 0, 1, 2
STICK, FORWARD, BACKWARD = 0, 1, 2

CONTACT_NAMES = ("NC", "Ck1", "Ck2")
SLIP_NAMES = ("Vc0", "Vcp", "Vcn")
FORCING_NAMES = ("OFF", "ON")


def mode_name(code: int) -> str:
    """Table 1 name ``{contact, slip, forcing}`` of a mode code."""
    contact, rest = divmod(int(code), 6)
    slip, forcing = divmod(rest, 2)
    return "{%s, %s, %s}" % (CONTACT_NAMES[contact], SLIP_NAMES[slip], FORCING_NAMES[forcing])


MODE_NAMES: tuple[str, ...] = tuple(mode_name(code) for code in range(18))


def pack(params: ModelParams, force: float, time_constant: float = 0.0) -> np.ndarray:
    """Parameter vector of the kernels, with event tolerances scaled for ``force`` [N].

    ``time_constant`` [s] is the coil's L/R (0: rectangular force).
    """
    if not (time_constant >= 0.0 and math.isfinite(time_constant)):
        raise ValueError(f"time_constant must be a finite number >= 0 s, got {time_constant!r}")
    p = np.zeros(N_PACKED)
    p[P_TAU] = time_constant
    p[P_MM], p[P_MC] = params.m_magnet, params.m_capsule
    p[P_G1], p[P_G2] = params.gap1, params.gap2
    p[P_K], p[P_K1], p[P_K2], p[P_C] = params.k, params.k1, params.k2, params.c
    p[P_PF] = params.friction_force
    p[P_MTOT] = params.m_magnet + params.m_capsule
    p[P_MRED] = params.m_magnet * params.m_capsule / p[P_MTOT]
    x_scale = (force + p[P_PF]) / params.k + params.gap1 + params.gap2
    v_scale = x_scale * math.sqrt(params.k / params.m_magnet)
    p[P_XSCALE], p[P_VSCALE] = x_scale, v_scale
    p[P_TOL_X] = 1e-13 * x_scale
    p[P_TOL_V] = 1e-13 * v_scale
    p[P_TOL_F] = 1e-13 * (force + p[P_PF]) + 64 * 2.2e-16 * (
        params.k1 * params.gap1 + params.k2 * params.gap2 + params.k * x_scale
    )
    return p


@njit(cache=True)
def mode_code(contact, slip, forcing):
    """Table 1 row of a mode."""
    return 6 * contact + 2 * slip + forcing


@njit(cache=True)
def slip_sign(slip):
    """+1 sliding forward, -1 sliding backward, 0 stuck."""
    if slip == FORWARD:
        return 1.0
    if slip == BACKWARD:
        return -1.0
    return 0.0


@njit(cache=True)
def contact_terms(p, contact):
    """Total stiffness K [N/m] and offset b [N] with fmc = K Xr + c Vr + b."""
    if contact == CK1:
        return p[P_K] + p[P_K1], -p[P_K1] * p[P_G1]
    if contact == CK2:
        return p[P_K] + p[P_K2], p[P_K2] * p[P_G2]
    return p[P_K], 0.0


@njit(cache=True)
def mode_coefficients(p, contact, slip, fe):
    """Constant coefficients of a mode under excitation force ``fe`` [N].

    Returns ``(stiffness K, offset b, Xr_eq, alpha, omega0_sq, momentum_rate)``:
    Xr - Xr_eq solves z'' + 2 alpha z' + omega0_sq z = 0 and the total momentum
    changes at ``momentum_rate`` [N] (0 while the capsule is stuck).
    """
    stiffness, offset = contact_terms(p, contact)
    s = slip_sign(slip)
    if slip == STICK:
        m_eff = p[P_MM]
        f_eff = fe - offset
        rate = 0.0
    else:
        m_eff = p[P_MRED]
        f_eff = m_eff * (fe / p[P_MM] + s * p[P_PF] / p[P_MC]) - offset
        rate = fe - s * p[P_PF]
    return stiffness, offset, f_eff / stiffness, p[P_C] / (2.0 * m_eff), stiffness / m_eff, rate


@njit(cache=True)
def damped_basis(t, alpha, omega0_sq):
    """``(e^{-alpha t} C(t), e^{-alpha t} S(t))`` of the homogeneous oscillator.

    C, S are cos(wd t), sin(wd t)/wd (under-damped), cosh, sinh/beta
    (over-damped) or 1, t (critical), so any homogeneous solution is
    z(t) = eC z0 + eS (z0' + alpha z0).
    """
    wd2 = omega0_sq - alpha * alpha
    if wd2 > 1e-14 * omega0_sq:
        wd = math.sqrt(wd2)
        e = math.exp(-alpha * t)
        return e * math.cos(wd * t), e * math.sin(wd * t) / wd
    if wd2 < -1e-14 * omega0_sq:
        beta = math.sqrt(-wd2)
        ep = math.exp((beta - alpha) * t)
        em = math.exp(-(beta + alpha) * t)
        return 0.5 * (ep + em), 0.5 * (ep - em) / beta
    e = math.exp(-alpha * t)
    return e, e * t


@njit(cache=True)
def homogeneous(z0, dz0, t, alpha, omega0_sq):
    """Value and derivative at t of the homogeneous solution with z(0)=z0, z'(0)=dz0."""
    ec, es = damped_basis(t, alpha, omega0_sq)
    return ec * z0 + es * (dz0 + alpha * z0), ec * dz0 - es * (omega0_sq * z0 + alpha * dz0)


@njit(cache=True)
def propagate(p, contact, slip, fe, u0, dt, out):
    """Closed-form state ``out = u(dt)`` of a mode started at ``u0 = (Xr, Vr, Xc, Vc)``."""
    stiffness, offset, xeq, alpha, w0sq, rate = mode_coefficients(p, contact, slip, fe)
    z, dz = homogeneous(u0[0] - xeq, u0[1], dt, alpha, w0sq)
    xr = xeq + z
    out[0] = xr
    out[1] = dz
    if slip == STICK:
        out[2] = u0[2]
        out[3] = u0[3]
    else:
        mm, mtot = p[P_MM], p[P_MTOT]
        momentum = mtot * u0[3] + mm * u0[1]
        out[2] = u0[2] + ((momentum + 0.5 * rate * dt) * dt - mm * (xr - u0[0])) / mtot
        out[3] = (momentum + rate * dt - mm * dz) / mtot


@njit(cache=True)
def interaction_force(p, contact, xr, vr):
    """fmc = k Xr + c Vr + H1 k1 (Xr - G1) + H2 k2 (Xr + G2) [N] in a given contact mode."""
    stiffness, offset = contact_terms(p, contact)
    return stiffness * xr + p[P_C] * vr + offset


@njit(cache=True)
def relative_acceleration(p, contact, slip, fe, xr, vr):
    """Xr'' [m/s^2] in a mode (eq. 5, third row)."""
    fmc = interaction_force(p, contact, xr, vr)
    acc = (fe - fmc) / p[P_MM]
    if slip != STICK:
        acc -= (fmc - slip_sign(slip) * p[P_PF]) / p[P_MC]
    return acc


@njit(cache=True)
def capsule_acceleration(p, contact, slip, xr, vr):
    """Vc' [m/s^2] in a mode (0 while stuck)."""
    if slip == STICK:
        return 0.0
    return (interaction_force(p, contact, xr, vr) - slip_sign(slip) * p[P_PF]) / p[P_MC]


@njit(cache=True)
def flow_jacobian(p, contact, slip, fe, dt, jac):
    """``jac`` = d z(dt) / d z(0) of a mode for the reduced state z = (Xr, Vr, Vc).

    The flow is affine in z, so this 3x3 matrix is exact for any starting state.
    A stuck capsule is held at Vc = 0 (the constrained Filippov flow), so its Vc
    row is zero: a perturbation of Vc dies at the stick it returns to.
    """
    stiffness, offset, xeq, alpha, w0sq, rate = mode_coefficients(p, contact, slip, fe)
    ec, es = damped_basis(dt, alpha, w0sq)
    jac[0, 0] = ec + alpha * es
    jac[0, 1] = es
    jac[0, 2] = 0.0
    jac[1, 0] = -w0sq * es
    jac[1, 1] = ec - alpha * es
    jac[1, 2] = 0.0
    if slip == STICK:
        jac[2, 0] = 0.0
        jac[2, 1] = 0.0
        jac[2, 2] = 0.0
    else:
        ratio = p[P_MM] / p[P_MTOT]
        jac[2, 0] = -ratio * jac[1, 0]
        jac[2, 1] = ratio * (1.0 - jac[1, 1])
        jac[2, 2] = 1.0


@njit(cache=True)
def start_jacobian(slip, jac):
    """``jac`` = d z(0+) / d z(0) of the reduced state z = (Xr, Vr, Vc) at the start of a map.

    Identity, except where the capsule starts stuck (``slip`` = STICK, Vc = 0 with
    |fmc| <= Pf): a perturbation dVc slides it for a time of the order of dVc, over
    which the magnet's velocity Vm = Vr + Vc changes only by that order, and it
    sticks again; so dVc becomes a perturbation dVr of the relative velocity.
    """
    for i in range(3):
        for j in range(3):
            jac[i, j] = 1.0 if i == j else 0.0
    if slip == STICK:
        jac[1, 2] = 1.0
        jac[2, 2] = 0.0


@njit(cache=True)
def vector_field(p, contact, slip, fe, xr, vr, out):
    """``out`` = dz/dt of the reduced state z = (Xr, Vr, Vc) in a mode."""
    out[0] = vr
    out[1] = relative_acceleration(p, contact, slip, fe, xr, vr)
    out[2] = capsule_acceleration(p, contact, slip, xr, vr)


@njit(cache=True)
def saltation_matrix(p, contact, slip_before, slip_after, fe, xr, vr, out):
    """Saltation matrix of a slip -> stick or slip reversal on the surface Vc = 0.

    S = I + (f+ - f-) n^T / (n . f-) with n = e_Vc.  Contact, stick -> slip and
    forcing events need none: the vector field is continuous across the first two
    and the last happens at a fixed time.
    """
    fm = np.empty(3)
    fp = np.empty(3)
    vector_field(p, contact, slip_before, fe, xr, vr, fm)
    vector_field(p, contact, slip_after, fe, xr, vr, fp)
    for i in range(3):
        for j in range(3):
            out[i, j] = 1.0 if i == j else 0.0
    if fm[2] != 0.0:
        for i in range(3):
            out[i, 2] += (fp[i] - fm[i]) / fm[2]


@njit(cache=True)
def periodic_drive(force, period, duty, tau):
    """Excitation force [N] of the periodic RL current at phase 0 and at the switch-off D T.

    The current of a rectangular voltage in periodic steady state: it rises towards
    ``force`` during the on-phase and decays towards 0 during the off-phase, and the
    value at phase 0 is what the off-phase leaves.  For tau = 0: (0, force).
    """
    if tau <= 0.0:
        return 0.0, force
    on_end = force * (-math.expm1(-duty * period / tau)) / (-math.expm1(-period / tau))
    return on_end * math.exp(-(1.0 - duty) * period / tau), on_end


@njit(cache=True)
def periodic_drive_derivatives(force, period, duty, tau, out):
    """``out[i, j]`` = d (Fe at phase 0, Fe at D T)_i / d (T, D, P_d)_j of ``periodic_drive``."""
    for i in range(2):
        for j in range(3):
            out[i, j] = 0.0
    if tau <= 0.0:
        out[1, 2] = 1.0
        return
    a = duty * period / tau
    b = (1.0 - duty) * period / tau
    one_a = -math.expm1(-a)
    one_q = -math.expm1(-(a + b))
    q = math.exp(-(a + b))
    fall = math.exp(-b)
    on_end = force * one_a / one_q
    d_da = force * (math.exp(-a) * one_q - one_a * q) / (one_q * one_q)
    d_db = -force * one_a * q / (one_q * one_q)
    da = (duty / tau, period / tau)
    db = ((1.0 - duty) / tau, -period / tau)
    for j in range(2):
        d_on_end = d_da * da[j] + d_db * db[j]
        out[1, j] = d_on_end
        out[0, j] = fall * d_on_end - fall * on_end * db[j]
    out[1, 2] = one_a / one_q
    out[0, 2] = fall * one_a / one_q


@njit(cache=True)
def psi(t, delta):
    """expm1(delta t) / delta, and t for delta = 0 [s]."""
    if delta == 0.0:
        return t
    return math.expm1(delta * t) / delta


@njit(cache=True)
def rl_particular(alpha, omega0_sq, lam, accel):
    """``(B0, B1, delta)`` of the particular solution ``(B0 + B1 psi(t, delta)) exp(-lam t)`` of
    z'' + 2 alpha z' + omega0_sq z = accel exp(-lam t)  (lam = 1/tau [1/s], accel [m/s^2]).

    Ordinarily B0 = accel / (lam^2 - 2 alpha lam + omega0_sq), B1 = delta = 0.  In an
    over-damped mode with an eigenvalue r1 within lam / 2 of -lam the e^{r1 t} part
    that cancels B0's growth near resonance is folded in: B0 = 0, delta = lam + r1,
    B1 = -accel / (lam + r2), exact and finite at and near r1 = -lam.
    """
    wd2 = omega0_sq - alpha * alpha
    if wd2 < -1e-14 * omega0_sq:
        beta = math.sqrt(-wd2)
        r_near, r_far = -alpha + beta, -alpha - beta
        if abs(lam + r_far) < abs(lam + r_near):
            r_near, r_far = r_far, r_near
        delta = lam + r_near
        if abs(delta) < 0.5 * lam:
            return 0.0, -accel / (lam + r_far), delta
    d = lam * lam - 2.0 * alpha * lam + omega0_sq
    if d == 0.0:
        d = RESONANCE * (lam * lam + omega0_sq)
    return accel / d, 0.0, 0.0


@njit(cache=True)
def rl_coefficients(p, alpha, w0sq, amp):
    """``(lam, B0, B1, delta)`` of the RL term of a mode whose exponential force amplitude is ``amp`` [N]."""
    lam = 1.0 / p[P_TAU]
    b0, b1, delta = rl_particular(alpha, w0sq, lam, amp / p[P_MM])
    return lam, b0, b1, delta


@njit(cache=True)
def propagate_rl(p, contact, slip, fe, amp, u0, dt, out):
    """Closed-form ``out = u(dt)`` of a mode under Fe(t) = fe + amp exp(-t / tau) [N], from u0."""
    stiffness, offset, xeq, alpha, w0sq, rate = mode_coefficients(p, contact, slip, fe)
    lam, b0, b1, delta = rl_coefficients(p, alpha, w0sq, amp)
    # z_E = (b0 + b1 psi) e, z_E' = ((b1 - lam b0) + b1 (delta - lam) psi) e
    z, dz = homogeneous(u0[0] - xeq - b0, u0[1] + lam * b0 - b1, dt, alpha, w0sq)
    e = math.exp(-lam * dt)
    ps = psi(dt, delta)
    xr = xeq + z + (b0 + b1 * ps) * e
    vr = dz + ((b1 - lam * b0) + b1 * (delta - lam) * ps) * e
    out[0] = xr
    out[1] = vr
    if slip == STICK:
        out[2] = u0[2]
        out[3] = u0[3]
    else:
        mm, mtot, tau = p[P_MM], p[P_MTOT], p[P_TAU]
        momentum = mtot * u0[3] + mm * u0[1]
        gained = -math.expm1(-lam * dt)
        out[2] = u0[2] + ((momentum + 0.5 * rate * dt) * dt + amp * tau * (dt - tau * gained) - mm * (xr - u0[0])) / mtot
        out[3] = (momentum + rate * dt + amp * tau * gained - mm * vr) / mtot


@njit(cache=True)
def propagate_drive(p, contact, slip, fe, amp, u0, dt, out):
    """``propagate`` when amp == 0 (the rectangle, bit for bit), else ``propagate_rl``."""
    if amp == 0.0:
        propagate(p, contact, slip, fe, u0, dt, out)
    else:
        propagate_rl(p, contact, slip, fe, amp, u0, dt, out)

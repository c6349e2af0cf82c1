"""Event location on the closed-form mode solutions.

Every event function of a mode is either

* affine-homogeneous, ``g(t) = A + w(t)`` with w a homogeneous solution of the
  mode's oscillator (contact surfaces Xr = G1, Xr = -G2 and the stick limits
  fmc = +-Pf), or
* the capsule velocity while sliding, ``g(t) = L0 + L1 t + w(t)``.

The extrema of w are known in closed form (zeros of another homogeneous
solution), so the time axis splits into pieces on which g is monotone; the first
piece whose end is on the wrong side brackets the event, and a safeguarded
Newton iteration refines it.  An event whose function cannot reach zero within
the oscillation's amplitude is skipped without a search.  A mode allows ``g >= -tol``; an event fires when g
crosses ``-tol``, so the state after the event lies strictly on the new side and
an event cannot fire twice.
"""

from __future__ import annotations

import math

from numba import njit

from sim_bench.model.modes import homogeneous

NO_EVENT = -1.0


@njit(cache=True)
def next_zero(z0, dz0, t_from, alpha, omega0_sq):
    """First zero after ``t_from`` of the homogeneous solution z(0)=z0, z'(0)=dz0 (inf if none)."""
    q = dz0 + alpha * z0
    wd2 = omega0_sq - alpha * alpha
    if wd2 > 1e-14 * omega0_sq:
        wd = math.sqrt(wd2)
        if z0 == 0.0 and q == 0.0:
            return math.inf
        # z ~ sin(wd t + phi) with phi = atan2(z0, q / wd)
        phi = math.atan2(z0, q / wd)
        n = math.floor((wd * t_from + phi) / math.pi) + 1.0
        t = (n * math.pi - phi) / wd
        if t <= t_from:
            t = ((n + 1.0) * math.pi - phi) / wd
        return t
    if wd2 < -1e-14 * omega0_sq:
        beta = math.sqrt(-wd2)
        if q == 0.0:
            return math.inf
        r = -z0 * beta / q
        if abs(r) >= 1.0:
            return math.inf
        t = math.atanh(r) / beta
        return t if t > t_from else math.inf
    if q == 0.0:
        return math.inf
    t = -z0 / q
    return t if t > t_from else math.inf


@njit(cache=True)
def amplitude_bound(w0, dw0, alpha, omega0_sq):
    """Upper bound of |w(t)| for t >= 0 (inf when not under-damped)."""
    wd2 = omega0_sq - alpha * alpha
    if wd2 <= 1e-14 * omega0_sq:
        return math.inf
    q = (dw0 + alpha * w0) / math.sqrt(wd2)
    return math.sqrt(w0 * w0 + q * q)


@njit(cache=True)
def _affine(a, w0, dw0, t, alpha, omega0_sq):
    w, dw = homogeneous(w0, dw0, t, alpha, omega0_sq)
    return a + w, dw


@njit(cache=True)
def first_violation_affine(a, w0, dw0, t_max, alpha, omega0_sq):
    """Earliest bracket ``(lo, hi)`` in [0, t_max] where ``a + w(t)`` becomes negative.

    ``a`` already includes the event tolerance.  Returns ``(0, 0)`` when g(0) < 0
    and ``(NO_EVENT, NO_EVENT)`` when g stays non-negative on [0, t_max].
    """
    if a + w0 < 0.0:
        return 0.0, 0.0
    if a > amplitude_bound(w0, dw0, alpha, omega0_sq):
        return NO_EVENT, NO_EVENT
    ddw0 = -2.0 * alpha * dw0 - omega0_sq * w0
    t_prev = 0.0
    while True:
        t_ext = next_zero(dw0, ddw0, t_prev, alpha, omega0_sq)
        t_end = t_ext if t_ext < t_max else t_max
        g, _ = _affine(a, w0, dw0, t_end, alpha, omega0_sq)
        if g < 0.0:
            return refine(a, 0.0, w0, dw0, t_prev, t_end, alpha, omega0_sq)
        if t_ext >= t_max:
            return NO_EVENT, NO_EVENT
        t_prev = t_ext


@njit(cache=True)
def _linear(l0, l1, w0, dw0, t, alpha, omega0_sq):
    w, dw = homogeneous(w0, dw0, t, alpha, omega0_sq)
    return l0 + l1 * t + w, l1 + dw


@njit(cache=True)
def refine(l0, l1, w0, dw0, lo, hi, alpha, omega0_sq):
    """Shrink [lo, hi] around the root of g = l0 + l1 t + w(t), given g(lo) >= 0 > g(hi) and g monotone.

    Safeguarded Newton: a step leaving the bracket becomes a bisection, and a
    converged step is pushed one tolerance across the root so that both ends of
    the bracket close in.
    """
    tol = 1e-15 + 4e-15 * hi
    t = 0.5 * (lo + hi)
    for _ in range(200):
        g, dg = _linear(l0, l1, w0, dw0, t, alpha, omega0_sq)
        if g < 0.0:
            hi = t
        else:
            lo = t
        if hi - lo <= 4.0 * tol:
            break
        tn = 0.5 * (lo + hi)
        if dg != 0.0:
            step = -g / dg
            if abs(step) < tol:
                step = tol if g >= 0.0 else -tol
            if lo < t + step < hi:
                tn = t + step
        t = tn
    return lo, hi


@njit(cache=True)
def _sign_change_root(l1, dw0, ddw0, lo, hi, alpha, omega0_sq):
    """Root of g'(t) = l1 + w'(t) in [lo, hi] where g' is monotone and changes sign."""
    d_lo, _ = _affine(l1, dw0, ddw0, lo, alpha, omega0_sq)
    if d_lo < 0.0:
        a, b, c = -l1, -dw0, -ddw0
    else:
        a, b, c = l1, dw0, ddw0
    lo2, hi2 = refine(a, 0.0, b, c, lo, hi, alpha, omega0_sq)
    return 0.5 * (lo2 + hi2)


@njit(cache=True)
def first_violation_linear(l0, l1, w0, dw0, t_max, alpha, omega0_sq):
    """Earliest bracket where ``g = l0 + l1 t + w(t)`` becomes negative on [0, t_max].

    g is monotone between the sign changes of g' = l1 + w', and g' is monotone
    between the zeros of w''; both are found in closed form.
    """
    if l0 + w0 < 0.0:
        return 0.0, 0.0
    if l0 + min(0.0, l1 * t_max) > amplitude_bound(w0, dw0, alpha, omega0_sq):
        return NO_EVENT, NO_EVENT
    ddw0 = -2.0 * alpha * dw0 - omega0_sq * w0
    dddw0 = -2.0 * alpha * ddw0 - omega0_sq * dw0
    t_piece = 0.0  # start of the current monotone piece of g
    u_prev = 0.0
    d_prev, _ = _affine(l1, dw0, ddw0, 0.0, alpha, omega0_sq)
    while True:
        u_ext = next_zero(ddw0, dddw0, u_prev, alpha, omega0_sq)
        u_end = u_ext if u_ext < t_max else t_max
        d_end, _ = _affine(l1, dw0, ddw0, u_end, alpha, omega0_sq)
        if (d_prev < 0.0) != (d_end < 0.0):
            r = _sign_change_root(l1, dw0, ddw0, u_prev, u_end, alpha, omega0_sq)
            g, _ = _linear(l0, l1, w0, dw0, r, alpha, omega0_sq)
            if g < 0.0:
                return refine(l0, l1, w0, dw0, t_piece, r, alpha, omega0_sq)
            t_piece = r
        if u_ext >= t_max:
            break
        u_prev = u_ext
        d_prev = d_end
    g, _ = _linear(l0, l1, w0, dw0, t_max, alpha, omega0_sq)
    if g < 0.0:
        return refine(l0, l1, w0, dw0, t_piece, t_max, alpha, omega0_sq)
    return NO_EVENT, NO_EVENT

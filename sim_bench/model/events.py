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

Under the RL excitation (coil time constant tau > 0) every event function gains a
term ``E(t) = (b0 + b1 t) exp(-lam t)`` (lam = 1/tau; b1 = 0 unless the forcing is
resonant with the mode): ``g = l0 + l1 t + w(t) + E(t)`` (``first_violation_rl``).
Between consecutive extrema of w and the extremum of E, the three terms are each
monotone, so endpoint values bound g from below: a piece whose bound is
non-negative holds no event, a piece on which all three move the same way is
monotone and bracketed at once, and any other piece is searched by safe steps,
each as long as the quadratic lower bound g(t) + g'(t) h - M h^2 / 2 (M bounding
|g''| on the piece, from the envelopes of w'' and E'') stays non-negative.  The
steps approach the first root from the left with Newton's quadratic rate, so the
event found is the earliest one.
"""

from __future__ import annotations

import math

from numba import njit

from sim_bench.model.modes import homogeneous, psi

NO_EVENT = -1.0
SAFE_STEPS = 100_000
"""steps of the safe search on one piece before it settles for the bracket it has"""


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


@njit(cache=True)
def _sup_linear_exp(rate, t):
    """sup over s >= t of s exp(-rate s) [s], rate > 0 [1/s]."""
    if rate <= 0.0:
        return math.inf
    if rate * t >= 1.0:
        return t * math.exp(-rate * t)
    return 1.0 / (math.e * rate)


@njit(cache=True)
def envelope(w0, dw0, t, alpha, omega0_sq):
    """Upper bound of |w(s)| for s >= t of the homogeneous solution w(0)=w0, w'(0)=dw0."""
    q = dw0 + alpha * w0
    wd2 = omega0_sq - alpha * alpha
    if wd2 > 1e-14 * omega0_sq:
        qq = q / math.sqrt(wd2)
        return math.sqrt(w0 * w0 + qq * qq) * math.exp(-alpha * t)
    rate = alpha - math.sqrt(max(-wd2, 0.0))
    if rate <= 0.0:
        return math.inf
    return abs(w0) * math.exp(-rate * t) + abs(q) * _sup_linear_exp(rate, t)


@njit(cache=True)
def exp_envelope(b0, b1, lam, delta, t):
    """Upper bound of |(b0 + b1 psi(s)) exp(-lam s)| for s >= t (psi = expm1(delta s) / delta,
    delta < lam)."""
    bound = abs(b0) * math.exp(-lam * t)
    if b1 != 0.0:
        # psi(s) exp(-lam s) rises from 0 to one maximum and decays
        peak = 1.0 / lam if delta == 0.0 else math.log1p(delta / (lam - delta)) / delta
        s = max(t, peak)
        bound += abs(b1) * psi(s, delta) * math.exp(-lam * s)
    return bound


@njit(cache=True)
def _rl_parts(l0, l1, w0, dw0, b0, b1, lam, delta, t, alpha, omega0_sq):
    """(l0 + l1 t, w(t), E(t), g'(t)) of g = l0 + l1 t + w + E, E = (b0 + b1 psi) exp(-lam t)."""
    w, dw = homogeneous(w0, dw0, t, alpha, omega0_sq)
    e = math.exp(-lam * t)
    ps = psi(t, delta)
    return l0 + l1 * t, w, (b0 + b1 * ps) * e, l1 + dw + ((b1 - lam * b0) + b1 * (delta - lam) * ps) * e


@njit(cache=True)
def refine_rl(l0, l1, w0, dw0, b0, b1, lam, delta, lo, hi, alpha, omega0_sq):
    """``refine`` for g = l0 + l1 t + w(t) + (b0 + b1 psi(t)) exp(-lam t), given g(lo) >= 0 > g(hi)."""
    tol = 1e-15 + 4e-15 * hi
    t = 0.5 * (lo + hi)
    for _ in range(200):
        a, w, e, dg = _rl_parts(l0, l1, w0, dw0, b0, b1, lam, delta, t, alpha, omega0_sq)
        g = a + w + e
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
def _safe_search(l0, l1, w0, dw0, b0, b1, lam, delta, ta, tb, g_b, alpha, omega0_sq):
    """Earliest bracket in [ta, tb] where g < 0 by safe steps (g(ta) >= 0); NO_EVENT if none."""
    ddw0 = -2.0 * alpha * dw0 - omega0_sq * w0
    dddw0 = -2.0 * alpha * ddw0 - omega0_sq * dw0
    c0, c1 = b1 - lam * b0, b1 * (delta - lam)
    m2 = envelope(ddw0, dddw0, ta, alpha, omega0_sq) + exp_envelope(
        c1 - lam * c0, c1 * (delta - lam), lam, delta, ta
    )
    t = ta
    t_safe = ta
    a, w, e, dg = _rl_parts(l0, l1, w0, dw0, b0, b1, lam, delta, t, alpha, omega0_sq)
    g = a + w + e
    for _ in range(SAFE_STEPS):
        if g < 0.0:
            return refine_rl(l0, l1, w0, dw0, b0, b1, lam, delta, t_safe, t, alpha, omega0_sq)
        if t >= tb:
            return NO_EVENT, NO_EVENT
        if m2 > 0.0:
            root = math.sqrt(dg * dg + 2.0 * m2 * g)
            h = (dg + root) / m2 if dg >= 0.0 else 2.0 * g / (root - dg)
        elif dg < 0.0:
            h = g / -dg
        else:
            h = tb - t
        tol = 1e-15 + 4e-15 * t
        t_safe = t
        if not h >= tol:
            probe = 4.0 * tol
            if dg < 0.0:
                probe = max(probe, -2.0 * g / dg)
            h = probe
        t = min(t + h, tb)
        a, w, e, dg = _rl_parts(l0, l1, w0, dw0, b0, b1, lam, delta, t, alpha, omega0_sq)
        g = a + w + e
    if g_b < 0.0:
        return refine_rl(l0, l1, w0, dw0, b0, b1, lam, delta, t_safe, tb, alpha, omega0_sq)
    return NO_EVENT, NO_EVENT


@njit(cache=True)
def first_violation_rl(l0, l1, w0, dw0, b0, b1, lam, delta, t_max, alpha, omega0_sq):
    """Earliest bracket in [0, t_max] where g = l0 + l1 t + w(t) + (b0 + b1 psi(t)) exp(-lam t) < 0.

    w is the homogeneous solution w(0)=w0, w'(0)=dw0; psi(t) = expm1(delta t) / delta.
    Returns ``(0, 0)`` when g(0) < 0 and ``(NO_EVENT, NO_EVENT)`` when g stays
    non-negative on [0, t_max].
    """
    a, w_a, e_a, _ = _rl_parts(l0, l1, w0, dw0, b0, b1, lam, delta, 0.0, alpha, omega0_sq)
    if a + w_a + e_a < 0.0:
        return 0.0, 0.0
    floor = l0 + min(0.0, l1 * t_max) - envelope(w0, dw0, 0.0, alpha, omega0_sq) - exp_envelope(b0, b1, lam, delta, 0.0)
    if floor > 0.0:
        return NO_EVENT, NO_EVENT
    ddw0 = -2.0 * alpha * dw0 - omega0_sq * w0
    # E' = (c0 + c1 psi) e vanishes once, where psi = -c0 / c1
    t_e = math.inf
    c0, c1 = b1 - lam * b0, b1 * (delta - lam)
    if c1 != 0.0:
        ps = -c0 / c1
        if ps > 0.0:
            if delta == 0.0:
                t_e = ps
            elif 1.0 + delta * ps > 0.0:
                t_e = math.log1p(delta * ps) / delta
    t_prev = 0.0
    while True:
        t_ext = next_zero(dw0, ddw0, t_prev, alpha, omega0_sq)
        t_end = t_ext if t_ext < t_max else t_max
        if t_prev < t_e < t_end:
            t_end = t_e
        b, w_b, e_b, _ = _rl_parts(l0, l1, w0, dw0, b0, b1, lam, delta, t_end, alpha, omega0_sq)
        g_b = b + w_b + e_b
        if min(a, b) + min(w_a, w_b) + min(e_a, e_b) < 0.0:
            falling = b <= a and w_b <= w_a and e_b <= e_a
            rising = b >= a and w_b >= w_a and e_b >= e_a
            if falling:
                if g_b < 0.0:
                    return refine_rl(l0, l1, w0, dw0, b0, b1, lam, delta, t_prev, t_end, alpha, omega0_sq)
            elif not rising:
                lo, hi = _safe_search(l0, l1, w0, dw0, b0, b1, lam, delta, t_prev, t_end, g_b, alpha, omega0_sq)
                if hi != NO_EVENT:
                    return lo, hi
        if t_end >= t_max:
            return NO_EVENT, NO_EVENT
        t_prev = t_end
        a, w_a, e_a = b, w_b, e_b


@njit(cache=True)
def extremes_rl(f0, w0, dw0, b0, b1, lam, delta, dt, alpha, omega0_sq, low, high):
    """``(min(low, f), max(high, f))`` over [0, dt] of f = f0 + w(t) + (b0 + b1 psi(t)) exp(-lam t).

    The interior extrema are the successive sign changes of f' = w' + E', each
    located as the first violation of s f' >= 0 from the previous one.
    """
    for t in (0.0, dt):
        a, w, e, _ = _rl_parts(f0, 0.0, w0, dw0, b0, b1, lam, delta, t, alpha, omega0_sq)
        f = a + w + e
        low = min(low, f)
        high = max(high, f)
    v0 = dw0
    dv0 = -2.0 * alpha * dw0 - omega0_sq * w0
    c0, c1 = b1 - lam * b0, b1 * (delta - lam)
    t = 0.0
    s = 1.0 if v0 + c0 >= 0.0 else -1.0
    for _ in range(SAFE_STEPS):
        lo, hi = first_violation_rl(0.0, 0.0, s * v0, s * dv0, s * c0, s * c1, lam, delta, dt - t, alpha, omega0_sq)
        if hi == NO_EVENT or hi <= 0.0:
            break
        a, w, e, _ = _rl_parts(f0, 0.0, w0, dw0, b0, b1, lam, delta, t + 0.5 * (lo + hi), alpha, omega0_sq)
        f = a + w + e
        low = min(low, f)
        high = max(high, f)
        v0, dv0 = homogeneous(v0, dv0, hi, alpha, omega0_sq)
        shift = math.exp(-lam * hi)
        c0, c1 = (c0 + c1 * psi(hi, delta)) * shift, c1 * math.exp((delta - lam) * hi)
        t += hi
        s = -s
        if t >= dt:
            break
    return low, high

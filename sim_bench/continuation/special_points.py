"""Detection and location of special points between consecutive branch points.

Smooth test functions change sign at a fold (det(M - I), a multiplier through
+1), a period doubling (det(M + I), through -1), grazing with k1 (max Xr - G1),
grazing with k2 (min Xr + G2) and the sticking boundary of a capsule at rest
(A_f - Pf: the capsule starts moving).  Their zeros are located on the branch by
Brent's method on the secant parameter, every trial orbit corrected back onto
the branch.  Any other change of the mode sequence is located by bisection and
classified from the sequences on either side.
"""

from __future__ import annotations

from dataclasses import dataclass
from difflib import SequenceMatcher

import numpy as np
from scipy.optimize import brentq

from sim_bench.continuation.branch import LOCATION_TOL, BranchPoint, Continuation, slides_throughout
from sim_bench.continuation.shooting import MapEvaluation, OrbitError, segment_table
from sim_bench.model.modes import (
    CK1,
    CK2,
    P_C,
    STICK,
    capsule_acceleration,
    interaction_force,
    mode_coefficients,
    propagate,
    relative_acceleration,
)

KINDS = ("grazing", "fold", "period_doubling", "stick_boundary", "mode_change")

RANK = {"mode_change": 0, "stick_boundary": 1, "grazing": 2, "fold": -1, "period_doubling": -1}
"""which of two coinciding mode-sequence changes names the point"""

MULTIPLIER_TOL = 1e-6
"""a located fold or period doubling whose multiplier misses +-1 by more than this is a
jump of the multipliers at a mode change, not a smooth bifurcation"""

BISECTION_WIDTH = 1e-12
JUMP_TOL = 1e-6
"""scaled distance between the orbits either side of a bisected change above which the
corrected secant jumped between two arms of the branch instead of resolving a change"""
CLUSTER_WIDTH = 1e-4
"""changes of one kind closer than this (in parameter scale units) are one event"""
CORNER_TOL = 1e-10
"""[m] an end point of a corner crossing this close to a constraint is its grazing point"""


@dataclass(frozen=True, eq=False)
class SpecialPoint:
    """A located special point of a branch.

    kind: one of KINDS; constraint: 'k1' or 'k2' for grazing, else None;
    condition: residual of the defining condition: |multiplier - (+-1)| for fold and
    period doubling, max Xr - G1 or min Xr + G2 [m] for grazing, A_f - Pf [N] for
    the capsule starting to move; for other changes of the mode sequence, located
    by bisection, the duration [s] of the shortest segment that appears there (None when
    none appears); bracket: secant width of the final bracket;
    modes_before / modes_after: Table 1 codes of the mode sequences either side.
    """

    kind: str
    point: BranchPoint
    constraint: str | None
    condition: float | None
    bracket: float
    modes_before: tuple[int, ...]
    modes_after: tuple[int, ...]

    @property
    def value(self) -> float:
        return self.point.value


def test_functions(cont: Continuation, ev: MapEvaluation) -> dict[str, float]:
    """Values of the smooth test functions at one orbit."""
    params = cont.map.params
    m = ev.monodromy
    eye = np.eye(3)
    return {
        "fold": float(np.linalg.det(m - eye)),
        "period_doubling": float(np.linalg.det(m + eye)),
        "k1": ev.xr_max - params.gap1,
        "k2": ev.xr_min + params.gap2,
        "rest": ev.max_force - params.friction_force,
    }


def _point(cont: Continuation, ev: MapEvaluation, a: BranchPoint) -> BranchPoint:
    return BranchPoint(ev, cont.parameter, cont.tangent_at(ev, a.tangent))


def _nearest_multiplier(ev: MapEvaluation, target: float) -> complex:
    mu = ev.multipliers
    return mu[np.argmin(np.abs(mu - target))]


def _locate_smooth(cont: Continuation, a: BranchPoint, b: BranchPoint, name: str) -> SpecialPoint | None:
    """Zero of one test function between a and b."""

    def g(theta: float) -> float:
        if theta <= 0.0:
            return test_functions(cont, a.evaluation)[name]
        if theta >= 1.0:
            return test_functions(cont, b.evaluation)[name]
        return test_functions(cont, cont.on_segment(a, b, theta, LOCATION_TOL))[name]

    try:
        theta = brentq(g, 0.0, 1.0, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
        ev = cont.on_segment(a, b, theta, LOCATION_TOL)
    except (ValueError, OrbitError, np.linalg.LinAlgError):
        # across a corner of the branch (grazing with a stiff constraint) the
        # secant leaves the curve; the crossing's end points lie on the surface
        if name not in ("k1", "k2"):
            return None
        ev = min((a.evaluation, b.evaluation), key=lambda e: abs(test_functions(cont, e)[name]))
        if abs(test_functions(cont, ev)[name]) > CORNER_TOL:
            return None
        return SpecialPoint("grazing", _point(cont, ev, a), name, test_functions(cont, ev)[name], 1.0,
                            a.evaluation.modes, b.evaluation.modes)
    eps = 1e-9
    try:
        left = cont.on_segment(a, b, theta - eps) if theta > eps else a.evaluation
        right = cont.on_segment(a, b, theta + eps) if theta < 1 - eps else b.evaluation
    except (OrbitError, np.linalg.LinAlgError):
        left, right = a.evaluation, b.evaluation
    if name in ("fold", "period_doubling"):
        if name == "fold" and slides_throughout(ev):
            return None  # the neutral velocity of an orbit without stick, not a fold
        target = 1.0 if name == "fold" else -1.0
        mu = _nearest_multiplier(ev, target)
        condition = float(abs(mu - target))
        if condition > MULTIPLIER_TOL:
            return None
        kind, constraint = name, None
    elif name in ("k1", "k2"):
        kind, constraint = "grazing", name
        condition = test_functions(cont, ev)[name]
    else:
        kind, constraint = "stick_boundary", None
        condition = test_functions(cont, ev)[name]
    return SpecialPoint(kind, _point(cont, ev, a), constraint, condition, 2 * eps, left.modes, right.modes)


def _classify_change(before: tuple[int, ...], after: tuple[int, ...]) -> tuple[str, str | None]:
    """Kind of a mode-sequence change: contact episodes -> grazing, stick phases -> stick_boundary."""

    def count(seq, pred):
        """Episodes of consecutive codes satisfying pred, the orbit being periodic (cyclic)."""
        episodes, inside = 0, False
        for code in seq:
            hit = pred(code)
            if hit and not inside:
                episodes += 1
            inside = hit
        if episodes > 1 and pred(seq[0]) and pred(seq[-1]):
            episodes -= 1
        return episodes

    for contact, name in ((CK1, "k1"), (CK2, "k2")):
        if count(before, lambda c: c // 6 == contact) != count(after, lambda c: c // 6 == contact):
            return "grazing", name
    if count(before, lambda c: (c % 6) // 2 == STICK) != count(after, lambda c: (c % 6) // 2 == STICK):
        return "stick_boundary", None
    return "mode_change", None


def change_condition(cont: Continuation, ev_lo: MapEvaluation, ev_hi: MapEvaluation, kind, constraint):
    """Defining condition of a mode-sequence change from the orbits either side of it.

    The side with more segments carries the new ones.  Grazing: the penetration of
    the new contact segments, min Xr + G2 or max Xr - G1 [m].  Otherwise the
    smallest of: the duration of a new segment [s] (a switch crossing another
    one), on either side the duration of a segment between a forcing edge and a
    state event [s] (a switch crossing the edge), Pf - |fmc| at an interior maximum of |fmc| while
    stuck [N] or |Vc| at an interior extremum while sliding [m/s] (tangency to the
    stick threshold or to Vc = 0: a new segment whose length grows like a square
    root).  Each vanishes at its kind of change.
    """
    lo, hi = segment_table(ev_lo, cont.map), segment_table(ev_hi, cont.map)
    rich, poor = (lo, hi) if len(lo) >= len(hi) else (hi, lo)
    matcher = SequenceMatcher(a=[r[0] for r in poor], b=[r[0] for r in rich], autojunk=False)
    new = [rich[j] for tag, _, _, j1, j2 in matcher.get_opcodes() if tag in ("insert", "replace") for j in range(j1, j2)]
    params = cont.map.params
    if kind == "grazing":
        contact = CK1 if constraint == "k1" else CK2
        depth = [r[3] - params.gap1 if contact == CK1 else r[2] + params.gap2 for r in new if r[0] // 6 == contact]
        if depth:
            return float(min(depth, key=abs))
    candidates = [r[1] for r in new]
    for ev, rows in ((ev_lo, lo), (ev_hi, hi)):
        candidates.extend(tangency_gaps(cont.map, ev))
        candidates.extend(_edge_gaps(rows))
    return float(min(candidates, key=abs)) if candidates else None


def _edge_gaps(rows) -> list[float]:
    """Durations [s] of the segments that begin or end at a forcing edge (a switch crossing the edge)."""
    out = []
    for i, row in enumerate(rows):
        after_edge = i == 0 or rows[i - 1][0] % 2 != row[0] % 2
        before_edge = i == len(rows) - 1 or rows[i + 1][0] % 2 != row[0] % 2
        if after_edge != before_edge:
            out.append(row[1])
    return out


def tangency_gaps(shooting, ev: MapEvaluation) -> list[float]:
    """Pf - |fmc| at interior maxima of |fmc| while stuck [N]; |Vc| at interior extrema while sliding [m/s]."""
    p = shooting.packed(float(ev.parameters[2]))
    pf = shooting.params.friction_force
    seg = ev.segments
    out = []
    for k in range(seg.shape[0]):
        stop = seg[k + 1, 0] if k + 1 < seg.shape[0] else ev.orbit_time
        dt = stop - seg[k, 0]
        if dt <= 0.0:
            continue
        contact, slip, forcing = int(seg[k, 5]), int(seg[k, 6]), int(seg[k, 7])
        fe = float(ev.parameters[2]) if forcing == 1 else 0.0
        u0 = seg[k, 1:5].copy()

        def state(t):
            u = np.empty(4)
            propagate(p, contact, slip, fe, u0, t, u)
            return u

        if slip == STICK:
            rate = lambda t: _fmc_rate(p, contact, slip, fe, state(t))  # noqa: E731
            value = lambda t: pf - abs(interaction_force(p, contact, state(t)[0], state(t)[1]))  # noqa: E731
        else:
            rate = lambda t: capsule_acceleration(p, contact, slip, state(t)[0], state(t)[1])  # noqa: E731
            value = lambda t: abs(state(t)[3])  # noqa: E731
        ts = np.linspace(0.0, dt, 65)
        rs = [rate(t) for t in ts]
        for i in range(64):
            if rs[i] == 0.0 or np.sign(rs[i]) != np.sign(rs[i + 1]):
                try:
                    t_ext = brentq(rate, ts[i], ts[i + 1], xtol=1e-16) if rs[i] != 0.0 else ts[i]
                except ValueError:
                    continue
                if 0.0 < t_ext < dt:
                    out.append(value(t_ext))
    return out


def _fmc_rate(p, contact, slip, fe, u) -> float:
    """d fmc / dt = K Vr + c Vr' in a mode."""
    stiffness, _, _, _, _, _ = mode_coefficients(p, contact, slip, fe)
    return stiffness * u[1] + p[P_C] * relative_acceleration(p, contact, slip, fe, u[0], u[1])


def _bisect_changes(cont, a: BranchPoint, b: BranchPoint, lo, hi, ev_lo, ev_hi, out, depth=0):
    """Every mode-sequence change in the secant interval [lo, hi]."""
    if ev_lo.modes == ev_hi.modes or depth > 60:
        return
    if hi - lo <= BISECTION_WIDTH:
        if np.max(np.abs(cont.to_y(ev_lo) - cont.to_y(ev_hi))) > JUMP_TOL:
            return  # the secant crosses a corner of the branch here: no orbit between the two sides
        kind, constraint = _classify_change(ev_lo.modes, ev_hi.modes)
        out.append((0.5 * (lo + hi), hi - lo, ev_lo, ev_hi, kind, constraint))
        return
    mid = 0.5 * (lo + hi)
    try:
        ev_mid = cont.on_segment(a, b, mid)
    except (OrbitError, np.linalg.LinAlgError):
        return
    _bisect_changes(cont, a, b, lo, mid, ev_lo, ev_mid, out, depth + 1)
    _bisect_changes(cont, a, b, mid, hi, ev_mid, ev_hi, out, depth + 1)


def locate_between(cont: Continuation, a: BranchPoint, b: BranchPoint) -> list[SpecialPoint]:
    """Special points of the branch between consecutive points a and b, in arclength order."""
    fa = test_functions(cont, a.evaluation)
    fb = test_functions(cont, b.evaluation)
    found: list[SpecialPoint] = []
    for name in fa:
        if fa[name] == 0.0 or np.sign(fa[name]) != np.sign(fb[name]):
            sp = _locate_smooth(cont, a, b, name)
            if sp is not None:
                found.append(sp)
    if a.evaluation.modes != b.evaluation.modes:
        changes: list = []
        _bisect_changes(cont, a, b, 0.0, 1.0, a.evaluation, b.evaluation, changes)
        scale = cont.pscale
        for theta, width, ev_lo, ev_hi, kind, constraint in changes:
            before, after = ev_lo.modes, ev_hi.modes
            try:
                ev = cont.on_segment(a, b, theta)
            except (OrbitError, np.linalg.LinAlgError):
                continue
            value = float(ev.parameters[cont.index])
            near = [sp for sp in found if abs(sp.value - value) < 1e-6 * scale]
            if any(RANK[sp.kind] >= RANK[kind] for sp in near):
                continue
            found = [sp for sp in found if all(sp is not n for n in near) or sp.kind in ("fold", "period_doubling")]
            condition = change_condition(cont, ev_lo, ev_hi, kind, constraint)
            found.append(SpecialPoint(kind, _point(cont, ev, a), constraint, condition, width, before, after))
    sign = np.sign(b.value - a.value) or 1.0
    found.sort(key=lambda sp: sign * sp.value)
    return _merge_clusters(found, cont.pscale)


def _merge_clusters(found: list[SpecialPoint], scale: float) -> list[SpecialPoint]:
    """One report for a burst of changes of the same kind closer than CLUSTER_WIDTH (scaled)."""
    kept: list[SpecialPoint] = []
    for sp in found:
        if any(k.kind == sp.kind and abs(k.value - sp.value) < CLUSTER_WIDTH * scale for k in kept):
            continue
        kept.append(sp)
    return kept

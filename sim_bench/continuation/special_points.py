"""Detection and location of special points between consecutive branch points.

Smooth test functions change sign at a fold (det(M - I), a multiplier through
+1), a period doubling (det(M + I), through -1), grazing with k1 (max Xr - G1),
grazing with k2 (min Xr + G2) and the sticking boundary of a capsule at rest
(A_f - Pf: the capsule starts moving).  Their zeros are located on the branch by
Brent's method on the secant parameter, every trial orbit corrected back onto
the branch.  Any other change of the mode sequence is located by bisection and
classified from the sequences on either side.

A fold or period doubling is a smooth bifurcation only where a multiplier passes
+-1 continuously, so it is searched for within the smooth pieces of a step: the
step minus the grazing layer of each grazing point in it (the orbits penetrating
the constraint by less than GRAZING_LAYER).  Inside that layer the stiff
contact's share of the monodromy grows from zero to order one like the square
root of the penetration, so the multipliers jump there rather than pass +-1 at a
resolvable parameter value: a crossing of +-1 across the layer is reported as the
grazing point it belongs to, with the fold or period doubling it induces recorded
on it (a non-smooth bifurcation in the sense of di Bernardo et al.,
Piecewise-smooth Dynamical Systems).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from difflib import SequenceMatcher

import numpy as np
from scipy.optimize import brentq

from sim_bench.continuation.branch import BOUNDARY_NEAR, LOCATION_TOL, BranchPoint, Continuation, slides_throughout
from sim_bench.continuation.shooting import MapEvaluation, OrbitError, segment_table
from sim_bench.model.modes import (
    CK1,
    CK2,
    P_C,
    STICK,
    capsule_acceleration,
    interaction_force,
    P_TAU,
    mode_coefficients,
    propagate_drive,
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
GRAZING_LAYER = BOUNDARY_NEAR
"""[m] penetration of a constraint within which the multipliers change with the contact's
onset (the branch's corner at grazing): a multiplier crossing +-1 there is induced by the grazing"""
MULTIPLIER_TESTS = {"fold": 1.0, "period_doubling": -1.0}
"""test functions of a multiplier crossing and the multiplier each one detects"""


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
    For a grazing point whose multipliers jump across +-1: induced, 'fold' or
    'period_doubling'; multiplier_jump, the Floquet multipliers at the two edges of the
    grazing layer (one of them the grazing orbit), in the branch's direction; crossing,
    the orbit inside the layer where det(M -+ I) changes sign, to the resolution of the
    orbits (a multiplier passes +-1 there, steeply or by a jump; a period-2n branch
    starts there).  None otherwise.
    """

    kind: str
    point: BranchPoint
    constraint: str | None
    condition: float | None
    bracket: float
    modes_before: tuple[int, ...]
    modes_after: tuple[int, ...]
    induced: str | None = None
    multiplier_jump: tuple[tuple[complex, ...], tuple[complex, ...]] | None = None
    crossing: BranchPoint | None = None

    @property
    def value(self) -> float:
        return self.point.value

    @property
    def doubling_orbit(self) -> BranchPoint | None:
        """Where a multiplier passes -1: the point of a period doubling, the crossing of an induced one."""
        if self.kind == "period_doubling":
            return self.point
        return self.crossing if self.induced == "period_doubling" else None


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


def _on_segment_test(cont: Continuation, a: BranchPoint, b: BranchPoint, name: str, lo, hi):
    """Test function ``name`` along the secant from a to b, at the known orbits (theta, ev) lo and hi at its ends."""
    f_lo, f_hi = test_functions(cont, lo[1])[name], test_functions(cont, hi[1])[name]

    def g(theta: float) -> float:
        if theta <= lo[0]:
            return f_lo
        if theta >= hi[0]:
            return f_hi
        return test_functions(cont, cont.on_segment(a, b, theta, LOCATION_TOL))[name]

    return g


def _locate_smooth(
    cont: Continuation, a: BranchPoint, b: BranchPoint, name: str, lo=None, hi=None
) -> SpecialPoint | None:
    """Zero of one test function between a and b, or between the orbits (theta, ev) lo and hi of the step."""
    lo = (0.0, a.evaluation) if lo is None else lo
    hi = (1.0, b.evaluation) if hi is None else hi
    g = _on_segment_test(cont, a, b, name, lo, hi)
    try:
        theta = brentq(g, lo[0], hi[0], xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
        ev = cont.on_segment(a, b, theta, LOCATION_TOL)
    except (ValueError, OrbitError, np.linalg.LinAlgError):
        # across a corner of the branch (grazing with a stiff constraint) the
        # secant leaves the curve; the crossing's end points lie on the surface
        if name not in ("k1", "k2"):
            return None
        ev = min((lo[1], hi[1]), key=lambda e: abs(test_functions(cont, e)[name]))
        if abs(test_functions(cont, ev)[name]) > CORNER_TOL:
            return None
        return SpecialPoint("grazing", _point(cont, ev, a), name, test_functions(cont, ev)[name], hi[0] - lo[0],
                            lo[1].modes, hi[1].modes)
    eps = 1e-9
    try:
        left = cont.on_segment(a, b, theta - eps) if theta - eps > lo[0] else lo[1]
        right = cont.on_segment(a, b, theta + eps) if theta + eps < hi[0] else hi[1]
    except (OrbitError, np.linalg.LinAlgError):
        left, right = lo[1], hi[1]
    if name in MULTIPLIER_TESTS:
        if name == "fold" and slides_throughout(ev):
            return None  # the neutral velocity of an orbit without stick, not a fold
        target = MULTIPLIER_TESTS[name]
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


def _theta(cont: Continuation, a: BranchPoint, b: BranchPoint, ev: MapEvaluation) -> float:
    """Secant fraction of an orbit corrected onto the branch from the secant a -> b."""
    ya, yb = cont.to_y(a.evaluation), cont.to_y(b.evaluation)
    chord = yb - ya
    return float((cont.to_y(ev) - ya) @ chord / (chord @ chord))


def _penetration(cont: Continuation, ev: MapEvaluation, constraint: str) -> float:
    """Depth [m] by which the orbit enters constraint 'k1' or 'k2' (negative: clear of it)."""
    g = test_functions(cont, ev)[constraint]
    return g if constraint == "k1" else -g


def _grazing_layer(cont: Continuation, a: BranchPoint, b: BranchPoint, sp: SpecialPoint):
    """The part of the step a -> b penetrating sp's constraint by less than GRAZING_LAYER.

    Its two edges (theta, ev) in secant order, one of them the grazing orbit; None
    when the step does not enter the contact or the secant cannot be followed
    into it (a corner crossing).
    """
    c = sp.constraint
    graze = (_theta(cont, a, b, sp.point.evaluation), sp.point.evaluation)
    inside = [end for end in ((0.0, a.evaluation), (1.0, b.evaluation)) if _penetration(cont, end[1], c) > 0.0]
    if not inside or abs(inside[0][0] - graze[0]) < BISECTION_WIDTH:
        return None
    end = inside[0]
    if _penetration(cont, end[1], c) > GRAZING_LAYER:
        try:
            theta = brentq(
                lambda t: _penetration(cont, cont.on_segment(a, b, t, LOCATION_TOL), c) - GRAZING_LAYER,
                *sorted((graze[0], end[0])), xtol=1e-13,
            )
            end = (theta, cont.on_segment(a, b, theta, LOCATION_TOL))
        except (ValueError, OrbitError, np.linalg.LinAlgError):
            return None
    return tuple(sorted((graze, end), key=lambda e: e[0]))


def _inside_layer(cont: Continuation, *evaluations: MapEvaluation) -> str | None:
    """The constraint whose grazing layer holds all the orbits (penetration in (0, GRAZING_LAYER]), if any."""
    for constraint in ("k1", "k2"):
        if all(0.0 < _penetration(cont, ev, constraint) <= GRAZING_LAYER for ev in evaluations):
            return constraint
    return None


def _induced(cont: Continuation, a: BranchPoint, b: BranchPoint, sp: SpecialPoint, name: str, lo, hi, sides):
    """The grazing point sp with the multiplier crossing ``name`` between lo and hi (theta, ev) of its layer.

    ``sides``: the orbits at the layer's two edges, whose multipliers are the jump.
    """
    target = MULTIPLIER_TESTS[name]
    jump = tuple(tuple(complex(m) for m in ev.multipliers) for ev in sides)
    try:
        theta = brentq(_on_segment_test(cont, a, b, name, lo, hi), lo[0], hi[0], xtol=1e-15, maxiter=200)
        crossing = cont.on_segment(a, b, theta, LOCATION_TOL)
    except (ValueError, OrbitError, np.linalg.LinAlgError):
        crossing = min((lo[1], hi[1]), key=lambda e: abs(_nearest_multiplier(e, target) - target))
    return replace(sp, induced=name, multiplier_jump=jump, crossing=_point(cont, crossing, a))


def _multiplier_crossings(cont: Continuation, a: BranchPoint, b: BranchPoint, found: list[SpecialPoint]) -> None:
    """Folds and period doublings of the step a -> b, appended to ``found``.

    Searched for within each smooth piece (between grazing layers); a crossing
    across a layer is recorded on that layer's grazing point in ``found``.
    """
    layers = []
    for i, sp in enumerate(found):
        if sp.kind == "grazing":
            layer = _grazing_layer(cont, a, b, sp)
            if layer is not None:
                layers.append((layer, i))
    if not layers and _inside_layer(cont, a.evaluation, b.evaluation) is not None:
        return  # no smooth piece: a crossing here belongs to the grazing point of the layer (locate_on_branch)
    pieces, cursor = [], (0.0, a.evaluation)
    for (lo, hi), i in sorted(layers, key=lambda item: item[0][0][0]):
        if lo[0] < cursor[0]:
            continue  # overlapping layers of two constraints: the first one holds
        pieces.extend([(cursor, lo, None), (lo, hi, i)])
        cursor = hi
    pieces.append((cursor, (1.0, b.evaluation), None))
    for name in MULTIPLIER_TESTS:
        for lo, hi, i in pieces:
            f_lo, f_hi = test_functions(cont, lo[1])[name], test_functions(cont, hi[1])[name]
            if f_lo != 0.0 and np.sign(f_lo) == np.sign(f_hi):
                continue
            if i is not None:
                found[i] = _induced(cont, a, b, found[i], name, lo, hi, (lo[1], hi[1]))
                continue
            sp = _locate_smooth(cont, a, b, name, lo, hi) if hi[0] > lo[0] else None
            if sp is not None:
                found.append(sp)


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
        amp = seg[k, 8] - fe if p[P_TAU] > 0.0 else 0.0
        u0 = seg[k, 1:5].copy()

        def state(t):
            u = np.empty(4)
            propagate_drive(p, contact, slip, fe, amp, u0, t, u)
            return u

        def fe_at(t):
            return fe + amp * np.exp(-t / p[P_TAU]) if amp != 0.0 else fe

        if slip == STICK:
            rate = lambda t: _fmc_rate(p, contact, slip, fe_at(t), state(t))  # noqa: E731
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


def locate_on_branch(cont: Continuation, points: list[BranchPoint]) -> list[SpecialPoint]:
    """Special points of a branch, step by step in arclength order.

    Where a corner crossing puts whole steps inside a grazing layer, a multiplier
    crossing +-1 in them is recorded on that grazing point too.
    """
    steps = [locate_between(cont, a, b) for a, b in zip(points, points[1:])]
    for i, found in enumerate(steps):
        for k, sp in enumerate(found):
            if sp.kind == "grazing" and sp.constraint is not None and sp.induced is None:
                found[k] = _induced_beyond_step(cont, points, i, sp)
    return [sp for found in steps for sp in found]


def _induced_beyond_step(cont: Continuation, points: list[BranchPoint], i: int, sp: SpecialPoint) -> SpecialPoint:
    """sp, grazing in step i, with the first multiplier crossing in the steps beyond it inside its layer."""
    c = sp.constraint
    graze = sp.point.evaluation
    forward = _penetration(cont, points[i + 1].evaluation, c) > 0.0
    if forward:
        beyond = [(points[j], points[j + 1], points[j + 1]) for j in range(i + 1, len(points) - 1)]
    else:
        beyond = [(points[j - 1], points[j], points[j - 1]) for j in range(i, 0, -1)]
    for a, b, far in beyond:
        if _inside_layer(cont, a.evaluation, b.evaluation) != c:
            break
        for name in MULTIPLIER_TESTS:
            if np.sign(test_functions(cont, graze)[name]) != np.sign(test_functions(cont, far.evaluation)[name]):
                sides = (graze, far.evaluation) if forward else (far.evaluation, graze)
                return _induced(cont, a, b, sp, name, (0.0, a.evaluation), (1.0, b.evaluation), sides)
    return sp


def locate_between(cont: Continuation, a: BranchPoint, b: BranchPoint) -> list[SpecialPoint]:
    """Special points of the branch between consecutive points a and b, in arclength order."""
    fa = test_functions(cont, a.evaluation)
    fb = test_functions(cont, b.evaluation)
    found: list[SpecialPoint] = []
    for name in fa:
        if name in MULTIPLIER_TESTS:
            continue
        if fa[name] == 0.0 or np.sign(fa[name]) != np.sign(fb[name]):
            sp = _locate_smooth(cont, a, b, name)
            if sp is not None:
                found.append(sp)
    _multiplier_crossings(cont, a, b, found)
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

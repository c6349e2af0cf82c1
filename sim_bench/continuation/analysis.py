"""One-parameter bifurcation analysis: branches from steady states, special points, period doubling.

``continue_orbits`` follows the periodic orbit reached from rest at the lower end
of the parameter range, locates every special point on it, switches onto the
period-2n branch at each period doubling, and starts a further branch from the
attractor at the upper end when that one is not already on a computed branch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_bench.continuation.branch import PARAMETER_SCALES, Branch, BranchPoint, Continuation, StepControl
from sim_bench.continuation.shooting import PARAMETERS, MapEvaluation, OrbitError, ShootingMap
from sim_bench.continuation.special_points import SpecialPoint, locate_on_branch
from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams

COLLAPSE_DISTANCE = 1e-6
"""scaled distance |P^n(z) - z| below which a period-2n orbit has merged back into period n"""


@dataclass
class ContinuationResult:
    """Branches of a one-parameter continuation and their special points."""

    parameter: str
    bounds: tuple[float, float]
    fixed: np.ndarray
    branches: list[Branch] = field(default_factory=list)

    @property
    def special_points(self) -> list[tuple[int, SpecialPoint]]:
        """(branch index, special point) pairs, branch by branch in arclength order."""
        return [(i, sp) for i, br in enumerate(self.branches) for sp in br.special]


def excitation_vector(excitation: Excitation) -> np.ndarray:
    """(T, D, P_d) [s, -, N]."""
    return np.array([excitation.period, excitation.duty, excitation.force])


def orbit_from_steady_state(shooting: ShootingMap, lam: np.ndarray, x0=None) -> MapEvaluation:
    """The attractor reached from x0 (rest when None) as a converged fixed point of P^n."""
    exc = Excitation(
        period=float(lam[0]), duty=float(lam[1]), force=float(lam[2]), time_constant=shooting.time_constant
    )
    ss = steady_state(shooting.params, exc, x0)
    x = ss.state
    z = np.array([x[0] - x[2], x[1] - x[3], x[3]])
    for n in sorted({1, ss.multiplicity}):
        if ss.multiplicity % n:
            continue
        try:
            ev = shooting.correct(z, lam, n)
        except OrbitError:
            continue
        if np.max(np.abs(ev.z - z) / ev.scales) < 1e-6:
            return ev
    if not ss.converged:
        raise OrbitError(f"no steady orbit at (T, D, P_d)={lam}: {ss.message}")
    return shooting.correct(z, lam, ss.multiplicity)


def _scan(cont: Continuation, branch: Branch) -> None:
    branch.special.extend(locate_on_branch(cont, branch.points))


def _on_branch(cont: Continuation, ev: MapEvaluation, branch: Branch) -> bool:
    """Whether the orbit ev (or its image after n periods) lies on the polyline of ``branch``."""
    if branch.multiplicity != ev.multiplicity or len(branch.points) < 2:
        return False
    ys = np.array([cont.to_y(p.evaluation) for p in branch.points])
    for z in (ev.z, ev.image) if ev.multiplicity == 1 else _phases(cont, ev):
        y = np.append(z / ev.scales, ev.parameters[cont.index] / cont.pscale)
        a, b = ys[:-1], ys[1:]
        d = b - a
        lengths = np.einsum("ij,ij->i", d, d)
        s = np.clip(np.einsum("ij,ij->i", y - a, d) / np.where(lengths > 0, lengths, 1.0), 0.0, 1.0)
        dist = np.linalg.norm(a + s[:, None] * d - y, axis=1)
        if np.any(dist < np.maximum(1e-6, 0.05 * np.sqrt(lengths))):
            return True
    return False


def _phases(cont: Continuation, ev: MapEvaluation):
    """The orbit's states at t = 0, T, ..., (n - 1) T."""
    z = ev.z
    out = [z]
    for _ in range(ev.multiplicity - 1):
        z = cont.map.evaluate(z, ev.parameters, 1).image
        out.append(z)
    return out


def switch_period_doubling(
    shooting: ShootingMap, cont: Continuation, sp: SpecialPoint, bounds, control: StepControl, known=()
) -> Branch | None:
    """Follow the period-2n branch born at a located period doubling (smooth or grazing-induced)."""
    origin = sp.doubling_orbit
    ev = origin.evaluation
    mu, vecs = np.linalg.eig(ev.monodromy)
    k = int(np.argmin(np.abs(mu + 1.0)))
    v = np.real(vecs[:, k]) / ev.scales
    w = np.append(v, 0.0)
    w /= np.linalg.norm(w)
    t1 = origin.tangent
    w = w - (w @ t1) * t1
    w /= np.linalg.norm(w)
    doubled = Continuation(shooting, cont.parameter, cont.fixed, 2 * cont.n)
    y0 = cont.to_y(ev)

    history: list[float] = []

    def collapsed(point: BranchPoint) -> bool:
        """The orbit has merged back into period n (or passed through the junction)."""
        e = point.evaluation
        distance = shooting.evaluate(e.z, e.parameters, cont.n).residual_norm
        history.append(distance)
        if distance < COLLAPSE_DISTANCE:
            return True
        return len(history) > 2 and history[-2] < history[-1] and history[-2] < 1e-2 * max(history)

    for ds in (1e-3, 1e-2, 1e-4, 3e-2):
        try:
            start = doubled.correct(y0 + ds * w, w)
        except (OrbitError, np.linalg.LinAlgError):
            continue
        if shooting.evaluate(start.z, start.parameters, cont.n).residual_norm < 10 * COLLAPSE_DISTANCE:
            continue
        if any(_on_branch(doubled, start, br) for br in known):
            return None
        points = doubled.run(start, 1.0, bounds, control, initial_tangent=w, stop=collapsed)
        if len(history) > 2 and history[-1] > history[-2] or history and history[-1] < COLLAPSE_DISTANCE:
            points.pop()
        if len(points) < 3:
            return None
        branch = Branch(cont.parameter, doubled.n, points, origin=f"period doubling at {origin.value:.9g}")
        _scan(doubled, branch)
        return branch
    return None


def continue_orbits(
    params: ModelParams,
    excitation: Excitation,
    parameter: str,
    bounds: tuple[float, float],
    *,
    max_multiplicity: int = 4,
    control: StepControl = StepControl(),
) -> ContinuationResult:
    """Bifurcation analysis of the capsule's periodic orbits in ``parameter`` over ``bounds`` [SI].

    ``excitation`` gives the two fixed parameters (its value of the continued one
    is ignored) and the coil time constant (0: the rectangle).  Branches: the attractor from rest at the lower bound, every
    period-2n branch born at a period doubling (n up to ``max_multiplicity``), and
    the attractor from rest at the upper bound when it lies on none of them.  An
    end without a periodic attractor (e.g. D P_d above the friction threshold,
    where the capsule accelerates without bound) starts no branch; OrbitError
    when neither end has one.
    """
    lo, hi = bounds
    if not lo < hi:
        raise ValueError(f"empty parameter range {bounds}")
    shooting = ShootingMap(params, excitation.time_constant)
    fixed = excitation_vector(excitation)
    index = PARAMETERS.index(parameter)
    result = ContinuationResult(parameter, (lo, hi), fixed)
    starts, failures = [], []
    for value, direction in ((lo, 1.0), (hi, -1.0)):
        lam = fixed.copy()
        lam[index] = value
        try:
            starts.append((orbit_from_steady_state(shooting, lam), direction))
        except OrbitError as exc:
            failures.append(str(exc))
    if not starts:
        raise OrbitError("; ".join(failures))
    pending: list[tuple[Continuation, Branch]] = []
    for start, direction in starts:
        cont = Continuation(shooting, parameter, fixed, start.multiplicity)
        if any(_on_branch(cont, start, br) for br in result.branches):
            continue
        points = cont.run(start, direction, (lo, hi), control)
        if direction < 0:
            points.reverse()
            points = [BranchPoint(p.evaluation, p.parameter, -p.tangent) for p in points]
        branch = Branch(parameter, cont.n, points, origin="steady state from rest")
        _scan(cont, branch)
        result.branches.append(branch)
        pending.append((cont, branch))
    while pending:
        cont, branch = pending.pop(0)
        if 2 * cont.n > max_multiplicity:
            continue
        for sp in list(branch.special):
            if sp.doubling_orbit is None:
                continue
            if any(_reaches(cont, br, sp, 2 * cont.n) for br in result.branches):
                continue
            doubled = switch_period_doubling(shooting, cont, sp, (lo, hi), control, result.branches)
            if doubled is None or _retraces(Continuation(shooting, parameter, fixed, doubled.multiplicity), doubled, result.branches):
                continue
            _drop_junction_folds(shooting, doubled, cont.n)
            result.branches.append(doubled)
            pending.append((Continuation(shooting, parameter, fixed, doubled.multiplicity), doubled))
    _drop_repeated_special_points(result)
    return result


def _retraces(cont: Continuation, new: Branch, known: list[Branch]) -> bool:
    """Whether most of a new branch lies on a known one (the same orbits, possibly phase-shifted)."""
    samples = new.points[:: max(1, len(new.points) // 7)][:7]
    for br in known:
        if br.multiplicity == new.multiplicity:
            hits = sum(_on_branch(cont, p.evaluation, br) for p in samples)
            if hits > len(samples) // 2:
                return True
    return False


def _reaches(cont: Continuation, branch: Branch, sp: SpecialPoint, multiplicity: int) -> bool:
    """Whether a period-``multiplicity`` branch already ends in (collapses onto) the period doubling ``sp``."""
    if branch.multiplicity != multiplicity or not branch.points:
        return False
    target = cont.to_y(sp.doubling_orbit.evaluation)
    for p in (branch.points[0], branch.points[-1]):
        if np.linalg.norm(cont.to_y(p.evaluation) - target) < 0.1:
            return True
    return False


def _drop_junction_folds(shooting: ShootingMap, branch: Branch, n: int) -> None:
    """A multiplier +1 of P^2n where the period-2n orbit meets period n is the pitchfork, not a fold."""
    branch.special = [
        sp
        for sp in branch.special
        if sp.kind != "fold"
        or shooting.evaluate(sp.point.evaluation.z, sp.point.evaluation.parameters, n).residual_norm > 1e-4
    ]


def _drop_repeated_special_points(result: ContinuationResult) -> None:
    """A branch can retrace part of another (or itself after a corner): report each point once."""
    seen: list[SpecialPoint] = []
    scale = 1e-6 * PARAMETER_SCALES[result.parameter]
    for branch in result.branches:
        kept = []
        for sp in branch.special:
            if any(
                old.kind == sp.kind
                and abs(old.value - sp.value) < scale
                and abs(old.point.velocity - sp.point.velocity) < 1e-6
                for old in seen
            ):
                continue
            kept.append(sp)
            seen.append(sp)
        branch.special = kept

"""Pseudo-arclength continuation of periodic orbits in one excitation parameter.

Unknowns are scaled: y = (Xr/xs, Vr/vs, Vc/vs, lambda/ls) with the model's state
scales (xs, vs) and the parameter scale ls of ``PARAMETER_SCALES``.  Each step
predicts along the unit tangent of the solution curve, corrects with Newton's
method on the shooting residual plus the arclength condition, and adapts the
step to the corrector's effort and the curve's turning.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_bench.continuation.shooting import PARAMETERS, MapEvaluation, OrbitError, ShootingMap, segment_table
from sim_bench.model.modes import CK1, CK2, NC, STICK

PARAMETER_SCALES = {"period": 1e-3, "duty": 1e-2, "force": 1e-4}
"""Unit of each parameter in the scaled coordinates [s, -, N]."""

NEWTON_TOL = 1e-12
LOCATION_TOL = 1e-15
"""corrector tolerance while locating special points: near grazing the multipliers
vary like the inverse square root of the penetration, so they need the orbit to
(nearly) machine precision"""
ACCEPT_TOL = 1e-10
MAX_CORRECTOR_ITERATIONS = 40
MAX_HALVINGS = 30
BOUNDARY_NEAR = 1e-9
"""distance from a grazing surface [m] within which a stalled march tries to cross it"""
BOUNDARY_LEVELS = (1e-11, 1e-10, 1e-9, 1e-8)
"""penetrations [m] of the first orbits across a grazing surface"""
CROSSING_HISTORY = 20
"""points back along the branch searched for the side a stalled march came from"""
GUARD_STEPS = 10
"""steps after a crossing that must stay on the new side of the surface"""


@dataclass(frozen=True)
class StepControl:
    """Arclength step bounds and the adaptation rule (scaled units)."""

    initial: float = 0.05
    minimum: float = 1e-6
    maximum: float = 0.5
    max_points: int = 4000
    max_turn: float = 0.2
    """largest angle between successive tangents [rad] before the step is retried smaller"""
    max_relative_change: float = 0.1
    """largest relative change of V_avg or A_f in one step before it is retried smaller"""


@dataclass(frozen=True, eq=False)
class BranchPoint:
    """A periodic orbit on a branch: its exact map evaluation and the curve's unit tangent."""

    evaluation: MapEvaluation
    parameter: str
    tangent: np.ndarray

    @property
    def value(self) -> float:
        """The continued parameter's value [SI]."""
        return float(self.evaluation.parameters[PARAMETERS.index(self.parameter)])

    @property
    def multipliers(self) -> np.ndarray:
        return self.evaluation.multipliers

    @property
    def stable(self) -> bool:
        """All Floquet multipliers inside the unit circle."""
        return self.evaluation.stable

    @property
    def velocity(self) -> float:
        return self.evaluation.velocity

    @property
    def max_force(self) -> float:
        return self.evaluation.max_force


@dataclass
class Branch:
    """Points of one continued branch in order of arclength, with its special points."""

    parameter: str
    multiplicity: int
    points: list[BranchPoint] = field(default_factory=list)
    special: list = field(default_factory=list)
    origin: str = ""
    """how the branch was started: 'steady state' or 'period doubling at ...'"""


class Continuation:
    """Shooting problem P^n(z) = z in the unknowns (z, lambda) for one free parameter."""

    def __init__(self, shooting: ShootingMap, parameter: str, fixed, multiplicity: int = 1):
        if parameter not in PARAMETERS:
            raise ValueError(f"parameter must be one of {PARAMETERS}, got {parameter!r}")
        self.map = shooting
        self.parameter = parameter
        self.index = PARAMETERS.index(parameter)
        self.fixed = np.asarray(fixed, dtype=float).copy()
        self.n = int(multiplicity)
        self.pscale = PARAMETER_SCALES[parameter]

    # coordinates -------------------------------------------------------------
    def zscale(self, lam) -> np.ndarray:
        return self.map.scales(float(lam[2]))

    def parameters(self, y) -> np.ndarray:
        lam = self.fixed.copy()
        lam[self.index] = y[3] * self.pscale
        return lam

    def state(self, y) -> np.ndarray:
        lam = self.parameters(y)
        return y[:3] * self.zscale(lam)

    def to_y(self, ev: MapEvaluation) -> np.ndarray:
        return np.append(ev.z / ev.scales, ev.parameters[self.index] / self.pscale)

    def evaluate(self, y) -> MapEvaluation:
        return self.map.evaluate(self.state(y), self.parameters(y), self.n)

    def system(self, ev: MapEvaluation):
        """Scaled residual (3,) and its Jacobian (3 x 4) with respect to y."""
        zs = ev.scales
        res = ev.residual / zs
        jac = np.empty((3, 4))
        jac[:, :3] = (ev.monodromy - np.eye(3)) * zs[None, :] / zs[:, None]
        jac[:, 3] = ev.parameter_jacobian[:, self.index] * self.pscale / zs
        return res, jac

    @staticmethod
    def tangent(jac: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Unit null vector of the 3 x 4 Jacobian, oriented along ``previous``."""
        bordered = np.vstack([jac, previous])
        t = np.linalg.solve(bordered, np.array([0.0, 0.0, 0.0, 1.0]))
        t /= np.linalg.norm(t)
        return t if t @ previous >= 0 else -t

    def tangent_at(self, ev: MapEvaluation, previous: np.ndarray) -> np.ndarray:
        return self.tangent(self.system(ev)[1], previous)

    # correctors --------------------------------------------------------------
    def correct(self, y_pred: np.ndarray, normal: np.ndarray, tol: float = NEWTON_TOL) -> MapEvaluation:
        """Damped Newton on {residual = 0, normal . (y - y_pred) = 0}.

        The map is only piecewise smooth: near a grazing contact with a stiff
        constraint its Jacobian varies like the square root of the penetration,
        so full Newton steps can cycle; a step is halved until the residual falls.
        """
        y = y_pred.copy()
        ev = self.evaluate(y)
        res, jac = self.system(ev)
        merit = float(np.max(np.abs(res)))
        for _ in range(MAX_CORRECTOR_ITERATIONS):
            if merit < tol:
                return ev
            full = np.vstack([jac, normal])
            rhs = -np.append(res, normal @ (y - y_pred))
            try:
                step = np.linalg.solve(full, rhs)
            except np.linalg.LinAlgError:
                break
            for _ in range(MAX_HALVINGS):
                y_try = y + step
                try:
                    ev_try = self.evaluate(y_try)
                except OrbitError:
                    step *= 0.5
                    continue
                res_try, jac_try = self.system(ev_try)
                merit_try = max(float(np.max(np.abs(res_try))), abs(float(normal @ (y_try - y_pred))))
                if merit_try < merit or merit_try < tol:
                    break
                step *= 0.5
            else:
                break
            y, ev, res, jac, merit = y_try, ev_try, res_try, jac_try, merit_try
        if ev.residual_norm < ACCEPT_TOL and abs(float(normal @ (y - y_pred))) < 1e-6:
            return ev
        raise OrbitError("pseudo-arclength corrector did not converge")

    def correct_at_value(self, ev: MapEvaluation, value: float) -> MapEvaluation:
        """Newton at fixed parameter value from the state of ``ev``."""
        lam = self.fixed.copy()
        lam[self.index] = value
        return self.map.correct(ev.z, lam, self.n, tol=NEWTON_TOL)

    # the march ---------------------------------------------------------------
    def run(
        self,
        start: MapEvaluation,
        direction: float,
        bounds: tuple[float, float],
        control: StepControl = StepControl(),
        initial_tangent: np.ndarray | None = None,
        stop=None,
    ) -> list[BranchPoint]:
        """March from ``start`` (a fixed point) until the parameter leaves ``bounds`` [SI].

        ``direction`` (+1 or -1) is the initial sign of d(lambda)/ds unless
        ``initial_tangent`` (scaled) gives the direction.  ``stop(point)`` may end
        the march early (returns True).  The last point lies exactly on a bound
        when the branch leaves through it.  The march also ends at an orbit whose
        capsule never sticks nor turns: its velocity is then neutral (multiplier
        exactly 1), which happens only where D P_d reaches the friction threshold
        and the periodic orbits give way to unbounded acceleration.
        """
        lo, hi = bounds
        seed = np.zeros(4)
        seed[3] = 1.0 if direction >= 0 else -1.0
        t = self.tangent_at(start, seed if initial_tangent is None else initial_tangent)
        points = [BranchPoint(start, self.parameter, t)]
        ds = control.initial
        y = self.to_y(start)
        guard = None
        while len(points) < control.max_points:
            y_pred = y + ds * t
            try:
                ev = self.correct(y_pred, t)
                t_new = self.tangent_at(ev, t)
                ok = True
            except (OrbitError, np.linalg.LinAlgError):
                ok = False
            if ok:
                turn = float(np.arccos(np.clip(t_new @ t, -1.0, 1.0)))
                prev = points[-1].evaluation
                change = max(
                    _relative_change(prev.velocity, ev.velocity, 1e-4),
                    _relative_change(prev.max_force, ev.max_force, 1e-3),
                )
                if ds > control.minimum and (turn > control.max_turn or change > control.max_relative_change):
                    ok = False
                if guard is not None and np.sign(self.boundary_values(ev).get(guard[0], np.nan)) != guard[1]:
                    ok = False
            if not ok:
                if ds <= control.minimum:
                    crossed = self.cross_boundary(points)
                    if not crossed:
                        break
                    points.extend(crossed[1])
                    guard = (crossed[0], np.sign(self.boundary_values(crossed[1][-1].evaluation)[crossed[0]]), GUARD_STEPS)
                    y, t = self.to_y(points[-1].evaluation), points[-1].tangent
                    ds = control.initial * 0.1
                    continue
                ds = max(0.5 * ds, control.minimum)
                continue
            value = float(ev.parameters[self.index])
            if value > hi or value < lo:
                bound = hi if value > hi else lo
                try:
                    end = self.correct_at_value(ev, bound)
                    points.append(BranchPoint(end, self.parameter, self.tangent_at(end, t)))
                except (OrbitError, np.linalg.LinAlgError):
                    pass
                break
            point = BranchPoint(ev, self.parameter, t_new)
            points.append(point)
            if guard is not None:
                guard = (guard[0], guard[1], guard[2] - 1) if guard[2] > 1 else None
            if stop is not None and stop(point) or slides_throughout(ev):
                break
            y, t = self.to_y(ev), t_new
            if turn < 0.25 * control.max_turn and change < 0.25 * control.max_relative_change:
                ds = min(1.5 * ds, control.maximum)
        return points

    def boundary_values(self, ev: MapEvaluation) -> dict[str, float]:
        """Signed distances [m] of the orbit from grazing k1 and k2.

        'k1', 'k2': of the global extremes (max Xr - G1, min Xr + G2); 'k1 local',
        'k2 local': of the contact episode or free extremum nearest to the surface
        (a second contact grazing while another contact persists).
        """
        params = self.map.params
        out = {"k1": ev.xr_max - params.gap1, "k2": ev.xr_min + params.gap2}
        rows = segment_table(ev, self.map)
        for name, contact in (("k1", CK1), ("k2", CK2)):

            def distance(row):
                return row[3] - params.gap1 if contact == CK1 else row[2] + params.gap2

            candidates = []
            for i, row in enumerate(rows):
                if row[0] // 6 == contact:
                    candidates.append(distance(row))
                elif row[0] // 6 == NC:
                    neighbours = (rows[i - 1][0] // 6, rows[(i + 1) % len(rows)][0] // 6)
                    if contact not in neighbours:
                        candidates.append(distance(row))
            if candidates:
                out[name + " local"] = min(candidates, key=abs)
        return out

    def cross_boundary(self, points: list[BranchPoint]):
        """Continue a branch through a grazing point where it has a corner.

        Near grazing with a stiff constraint the orbit's Jacobian changes over a
        penetration far below any useful step, so the curve has a corner there and
        the tangent predictor misses its continuation.  When the last point is
        within BOUNDARY_NEAR of a grazing surface, solve {residual = 0, distance =
        level} on the side opposite to the last point farther away than that, for
        the levels of BOUNDARY_LEVELS beyond the last point's, each tangent
        oriented away from the previous point.  Returns (surface name, points) or None.
        """
        last = points[-1]
        values = self.boundary_values(last.evaluation)
        for name, g0 in sorted(values.items(), key=lambda kv: abs(kv[1])):
            if abs(g0) > BOUNDARY_NEAR:
                continue
            far = [self.boundary_values(p.evaluation).get(name, np.nan) for p in points[-CROSSING_HISTORY:-1]]
            far = [g for g in far if abs(g) > BOUNDARY_NEAR]
            if not far:
                continue
            side = -np.sign(far[-1])
            y_prev = self.to_y(last.evaluation)
            t_prev = last.tangent
            found = []
            try:
                for level in BOUNDARY_LEVELS:
                    if side * g0 >= level:
                        continue
                    ev = self._solve_on_level(y_prev, name, side * level)
                    y = self.to_y(ev)
                    t = self.tangent(self.system(ev)[1], t_prev)
                    if t @ (y - y_prev) < 0:
                        t = -t
                    found.append(BranchPoint(ev, self.parameter, t))
                    y_prev, t_prev = y, t
            except (OrbitError, np.linalg.LinAlgError):
                pass
            if found:
                return name, found
        return None

    def _solve_on_level(self, y0: np.ndarray, name: str, target: float) -> MapEvaluation:
        """Newton on {residual = 0, boundary distance ``name`` = target}, gradient by differences."""
        y = y0.copy()
        for _ in range(MAX_CORRECTOR_ITERATIONS):
            ev = self.evaluate(y)
            res, jac = self.system(ev)
            g = self.boundary_values(ev)[name] - target
            if max(float(np.max(np.abs(res))), abs(g) / abs(target) * 1e-6) < NEWTON_TOL:
                return ev
            grad = np.empty(4)
            for j in range(4):
                h = 1e-9
                yp = y.copy()
                yp[j] += h
                grad[j] = (self.boundary_values(self.evaluate(yp)).get(name, np.nan) - target - g) / h
            step = np.linalg.solve(np.vstack([jac, grad]), -np.append(res, g))
            y = y + step
        ev = self.evaluate(y)
        if ev.residual_norm < ACCEPT_TOL:
            return ev
        raise OrbitError("no orbit found across the grazing boundary")

    def on_segment(self, a: BranchPoint, b: BranchPoint, theta: float, tol: float = NEWTON_TOL) -> MapEvaluation:
        """The orbit on the branch between points a and b at secant fraction ``theta``."""
        ya, yb = self.to_y(a.evaluation), self.to_y(b.evaluation)
        chord = yb - ya
        normal = chord / np.linalg.norm(chord)
        return self.correct(ya + theta * chord, normal, tol)


def slides_throughout(ev: MapEvaluation) -> bool:
    """The capsule slides in one direction during the whole orbit (never sticks, never turns)."""
    slips = {(code % 6) // 2 for code in ev.modes}
    return len(slips) == 1 and STICK not in slips


def _relative_change(a: float, b: float, floor: float) -> float:
    return abs(b - a) / max(abs(a), abs(b), floor)

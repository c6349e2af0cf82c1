"""Two-parameter continuation in (D, T) of grazing, fold, iso-A_f and iso-V_avg curves.

Unknowns y = (z scaled, T / 1 ms, D / 0.01); equations: the shooting residual
P^n(z) - z = 0 and one scalar condition h(orbit) = value, with h one of
``CONDITIONS`` (its gradient exact for V_avg, by central differences otherwise;
the shooting part exact).
The curve is followed by pseudo-arclength steps in both directions from a
start orbit until it leaves the (T, D) box.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_bench.continuation.branch import ACCEPT_TOL, MAX_HALVINGS, NEWTON_TOL, PARAMETER_SCALES
from sim_bench.continuation.shooting import MapEvaluation, OrbitError, ShootingMap

CONDITIONS = ("grazing_k1", "grazing_k2", "fold", "max_force", "velocity")


def condition_value(shooting: ShootingMap, ev: MapEvaluation, kind: str) -> float:
    """h(orbit) [SI]: max Xr - G1, min Xr + G2 [m], det(M - I), A_f [N] or V_avg [m/s]."""
    if kind == "grazing_k1":
        return ev.xr_max - shooting.params.gap1
    if kind == "grazing_k2":
        return ev.xr_min + shooting.params.gap2
    if kind == "fold":
        return float(np.linalg.det(ev.monodromy - np.eye(3)))
    if kind == "max_force":
        return ev.max_force
    if kind == "velocity":
        return ev.velocity
    raise ValueError(f"condition must be one of {CONDITIONS}, got {kind!r}")


CONDITION_SCALES = {"grazing_k1": 1e-6, "grazing_k2": 1e-6, "fold": 1.0, "max_force": 1e-3, "velocity": 1e-3}


@dataclass
class Curve:
    """Points of a two-parameter curve at P_d = force [N], ordered along it; a closed one repeats its start."""

    kind: str
    value: float
    force: float
    points: list[MapEvaluation] = field(default_factory=list)
    closed: bool = False


class CurveProblem:
    """{P^n(z) = z, h = value} in the unknowns (z, T, D) at fixed P_d."""

    def __init__(self, shooting: ShootingMap, kind: str, value: float, force: float, multiplicity: int = 1):
        if kind not in CONDITIONS:
            raise ValueError(f"condition must be one of {CONDITIONS}, got {kind!r}")
        self.map, self.kind, self.value, self.force, self.n = shooting, kind, float(value), float(force), multiplicity
        self.pscale = np.array([PARAMETER_SCALES["period"], PARAMETER_SCALES["duty"]])
        self.hscale = CONDITION_SCALES[kind]

    def to_y(self, ev: MapEvaluation) -> np.ndarray:
        return np.concatenate([ev.z / ev.scales, ev.parameters[:2] / self.pscale])

    def evaluate(self, y) -> MapEvaluation:
        zs = self.map.scales(self.force)
        lam = np.array([y[3] * self.pscale[0], y[4] * self.pscale[1], self.force])
        return self.map.evaluate(y[:3] * zs, lam, self.n)

    def h(self, ev: MapEvaluation) -> float:
        return (condition_value(self.map, ev, self.kind) - self.value) / self.hscale

    def system(self, y, ev: MapEvaluation):
        """Scaled residual (4,) and Jacobian (4 x 5)."""
        zs = ev.scales
        jac = np.zeros((4, 5))
        jac[:3, :3] = (ev.monodromy - np.eye(3)) * zs[None, :] / zs[:, None]
        jac[:3, 3:] = ev.parameter_jacobian[:, :2] * self.pscale[None, :] / zs[:, None]
        h0 = self.h(ev)
        if self.kind == "velocity":
            grad = ev.velocity_gradient
            jac[3, :3] = grad[:3] * zs / self.hscale
            jac[3, 3:] = grad[3:5] * self.pscale / self.hscale
            return np.append(ev.residual / zs, h0), jac
        for j in range(5):
            step = 1e-7
            yp, ym = y.copy(), y.copy()
            yp[j] += step
            ym[j] -= step
            jac[3, j] = (self.h(self.evaluate(yp)) - self.h(self.evaluate(ym))) / (2 * step)
        return np.append(ev.residual / zs, h0), jac

    def tangent(self, jac, previous) -> np.ndarray:
        t = np.linalg.solve(np.vstack([jac, previous]), np.array([0.0, 0.0, 0.0, 0.0, 1.0]))
        t /= np.linalg.norm(t)
        return t if t @ previous >= 0 else -t

    def correct(self, y_pred, normal, max_iterations: int = 30) -> tuple[np.ndarray, MapEvaluation]:
        """Damped Newton on {residual = 0, h = value, normal . (y - y_pred) = 0}."""
        y = y_pred.copy()
        ev = self.evaluate(y)
        res, jac = self.system(y, ev)
        merit = float(np.max(np.abs(res)))
        for _ in range(max_iterations):
            if merit < NEWTON_TOL:
                return y, ev
            step = np.linalg.solve(np.vstack([jac, normal]), -np.append(res, normal @ (y - y_pred)))
            for _ in range(MAX_HALVINGS):
                y_try = y + step
                try:
                    ev_try = self.evaluate(y_try)
                    res_try = np.append(ev_try.residual / ev_try.scales, self.h(ev_try))
                except OrbitError:
                    step *= 0.5
                    continue
                merit_try = max(float(np.max(np.abs(res_try))), abs(float(normal @ (y_try - y_pred))))
                if merit_try < merit or merit_try < NEWTON_TOL:
                    break
                step *= 0.5
            else:
                break
            y, ev = y_try, ev_try
            res, jac = self.system(y, ev)
            merit = merit_try
        if ev.residual_norm < ACCEPT_TOL and abs(self.h(ev)) < 1e-8:
            return y, ev
        raise OrbitError(f"no orbit with {self.kind} = {self.value:g} near (T, D)={ev.parameters[:2]}")

    def start(self, ev: MapEvaluation, max_iterations: int = 40) -> tuple[np.ndarray, MapEvaluation]:
        """Correct a nearby orbit onto the curve by damped minimum-norm Newton steps."""
        y = self.to_y(ev)
        res, jac = self.system(y, ev)
        merit = float(np.max(np.abs(res)))
        for _ in range(max_iterations):
            if merit < NEWTON_TOL:
                break
            step = -np.linalg.lstsq(jac, res, rcond=None)[0]
            for _ in range(MAX_HALVINGS):
                try:
                    ev_try = self.evaluate(y + step)
                    res_try = np.append(ev_try.residual / ev_try.scales, self.h(ev_try))
                except OrbitError:
                    step *= 0.5
                    continue
                if float(np.max(np.abs(res_try))) < merit:
                    break
                step *= 0.5
            else:
                break
            y, ev = y + step, ev_try
            res, jac = self.system(y, ev)
            merit = float(np.max(np.abs(res)))
        if ev.residual_norm < ACCEPT_TOL and abs(self.h(ev)) < 1e-8:
            return y, ev
        raise OrbitError(f"no orbit with {self.kind} = {self.value:g} near (T, D)={ev.parameters[:2]}")

    def march(self, y, ev, direction, bounds, ds=0.3, max_points=400) -> list[MapEvaluation]:
        """Points from (y, ev) along one direction until (T, D) leaves ``bounds`` or the curve closes.

        A closed curve ends with its start point repeated.
        """
        (tlo, thi), (dlo, dhi) = bounds
        y_start = y.copy()
        travelled = 0.0
        res, jac = self.system(y, ev)
        seed = np.zeros(5)
        seed[3] = direction
        t = self.tangent(jac, seed)
        out = []
        while len(out) < max_points:
            try:
                y_new, ev_new = self.correct(y + ds * t, t)
                t_new = self.tangent(self.system(y_new, ev_new)[1], t)
            except (OrbitError, np.linalg.LinAlgError):
                if ds < 1e-4:
                    break
                ds *= 0.5
                continue
            if (y_new - y) @ t <= 0.0:
                if ds < 1e-4:
                    break
                ds *= 0.5
                continue
            if np.arccos(np.clip(t @ t_new, -1, 1)) > 0.3 and ds > 1e-4:
                ds *= 0.5
                continue
            period, duty = ev_new.parameters[:2]
            if not (tlo <= period <= thi and dlo <= duty <= dhi):
                break
            out.append(ev_new)
            travelled += float(np.linalg.norm(y_new - y))
            y, t = y_new, t_new
            if travelled > 4 * ds and np.linalg.norm(y - y_start) < 1.5 * ds and len(out) > 8:
                out.append(ev)
                break
            ds = min(ds * 1.3, 1.0)
        return out

    def follow(self, ev: MapEvaluation, bounds) -> Curve:
        """The whole curve through (a correction of) ``ev`` inside the (T, D) box ``bounds``."""
        y, ev = self.start(ev)
        ahead = self.march(y, ev, 1.0, bounds)
        if ahead and ahead[-1] is ev:
            return Curve(self.kind, self.value, self.force, [ev] + ahead, closed=True)
        back = self.march(y, ev, -1.0, bounds)
        return Curve(self.kind, self.value, self.force, back[::-1] + [ev] + ahead)

    def locate_extremum(self, curve: Curve, of: str, sign: float) -> MapEvaluation | None:
        """Maximum (sign=+1) or minimum (sign=-1) of V_avg or A_f along the curve, refined on it."""
        if len(curve.points) < 3:
            return max(curve.points, key=lambda e: sign * _measure(e, of)) if curve.points else None
        values = np.array([sign * _measure(e, of) for e in curve.points])
        i = int(np.argmax(values))
        if i in (0, len(values) - 1):
            return curve.points[i]
        ya, yb = self.to_y(curve.points[i - 1]), self.to_y(curve.points[i + 1])
        chord = yb - ya
        normal = chord / np.linalg.norm(chord)

        def f(theta):
            return -sign * _measure(self.correct(ya + theta * chord, normal)[1], of)

        from scipy.optimize import minimize_scalar

        try:
            best = minimize_scalar(f, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-10})
            ev = self.correct(ya + best.x * chord, normal)[1]
        except (OrbitError, np.linalg.LinAlgError):
            return curve.points[i]
        return ev if sign * _measure(ev, of) >= values[i] else curve.points[i]


def _measure(ev: MapEvaluation, of: str) -> float:
    return ev.velocity if of == "velocity" else ev.max_force


def follow_special_points(shooting: ShootingMap, result, kind: str, bounds, constraint: str = "k2") -> list[Curve]:
    """Two-parameter curves in (T, D) through the grazing or fold points of a one-parameter result.

    ``result`` is a ContinuationResult in T or D; ``kind`` is 'grazing' (with
    ``constraint`` 'k1' or 'k2') or 'fold'.  A point already lying on a computed
    curve is not followed again.
    """
    if kind not in ("grazing", "fold"):
        raise ValueError(f"kind must be 'grazing' or 'fold', got {kind!r}")
    condition = f"grazing_{constraint}" if kind == "grazing" else "fold"
    curves: list[Curve] = []
    for _, sp in result.special_points:
        if sp.kind != kind or (kind == "grazing" and sp.constraint != constraint):
            continue
        ev = sp.point.evaluation
        if any(_passes_near(curve, ev) for curve in curves):
            continue
        problem = CurveProblem(shooting, condition, 0.0, float(ev.parameters[2]), ev.multiplicity)
        try:
            curves.append(problem.follow(ev, bounds))
        except (OrbitError, np.linalg.LinAlgError):
            continue
    return curves


def follow_level(shooting: ShootingMap, kind: str, value: float, force: float, bounds, seeds) -> list[Curve]:
    """Level curves {kind = value} in (T, D) through (corrections of) the seed orbits.

    Seeds are tried in order; one whose correction fails is skipped, and one
    already on a computed curve is not followed again.
    """
    curves: list[Curve] = []
    for seed in seeds:
        if any(_passes_near(c, seed) for c in curves):
            continue
        problem = CurveProblem(shooting, kind, value, force, seed.multiplicity)
        try:
            curve = problem.follow(seed, bounds)
        except (OrbitError, np.linalg.LinAlgError):
            continue
        if not any(_passes_near(c, curve.points[len(curve.points) // 2]) for c in curves):
            curves.append(curve)
    return curves


def _passes_near(curve: Curve, ev: MapEvaluation) -> bool:
    """Whether the curve's polyline in (T / 1 ms, D / 0.01) passes near the orbit's (T, D).

    Near: within 0.02 plus a fifth of the local segment length (the chord of a
    curved piece strays from it by about that much)."""
    if not curve.points or curve.points[0].multiplicity != ev.multiplicity:
        return False
    scale = np.array([PARAMETER_SCALES["period"], PARAMETER_SCALES["duty"]])
    pts = np.array([e.parameters[:2] for e in curve.points]) / scale
    q = ev.parameters[:2] / scale
    if len(pts) == 1:
        return bool(np.linalg.norm(pts[0] - q) < 0.05)
    a, d = pts[:-1], np.diff(pts, axis=0)
    lengths = np.einsum("ij,ij->i", d, d)
    s = np.clip(np.einsum("ij,ij->i", q - a, d) / np.where(lengths > 0, lengths, 1.0), 0.0, 1.0)
    return bool(np.any(np.linalg.norm(a + s[:, None] * d - q, axis=1) < 0.02 + 0.2 * np.sqrt(lengths)))

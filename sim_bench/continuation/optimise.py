"""Safe-speed operating points: max V_avg under a cap on A_f, or least A_f for a wanted V_avg.

Candidates are stable periodic orbits.  A coarse (T, D) grid of attractors from
rest seeds the search; the optimum is then sought on the level curve of the
constraint (two-parameter continuation, optimum located along the curve) and,
for the speed problem, also in the interior by a Nelder-Mead search on the
attractor; the best feasible candidate wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from sim_bench.continuation.analysis import orbit_from_steady_state
from sim_bench.continuation.curves import CurveProblem, follow_level
from sim_bench.continuation.shooting import MapEvaluation, OrbitError, ShootingMap
from sim_bench.params import ModelParams

DEFAULT_BOUNDS = ((20e-3, 80e-3), (0.1, 0.9))
"""default search box ((T_lo, T_hi) [s], (D_lo, D_hi) [-])"""
PERIOD_SCALE = 1e-3
"""[s] the Nelder-Mead search runs on (T / PERIOD_SCALE, D) so both coordinates are of order one"""
SEEDS = 5
"""grid orbits nearest to the constraint's level from which level curves are followed"""


@dataclass(frozen=True)
class OperatingPoint:
    """The chosen (T, D) [s, -] at P_d [N], its V_avg [m/s], A_f [N] and orbit."""

    period: float
    duty: float
    force: float
    velocity: float
    max_force: float
    orbit: MapEvaluation


def _attractor(shooting, period, duty, force) -> MapEvaluation | None:
    try:
        return orbit_from_steady_state(shooting, np.array([period, duty, force]))
    except (OrbitError, ValueError, np.linalg.LinAlgError):
        return None


def attractor_grid(shooting, bounds, force, shape=(25, 17)) -> list[MapEvaluation]:
    """Attractors from rest on a shape[0] x shape[1] grid over the (T, D) box, as fixed points."""
    (tlo, thi), (dlo, dhi) = bounds
    out = []
    for period in np.linspace(tlo, thi, shape[0]):
        for duty in np.linspace(dlo, dhi, shape[1]):
            ev = _attractor(shooting, period, duty, force)
            if ev is not None:
                out.append(ev)
    return out


def optimise(
    params: ModelParams,
    force: float,
    *,
    max_force: float | None = None,
    velocity: float | None = None,
    bounds=DEFAULT_BOUNDS,
    time_constant: float = 0.0,
) -> OperatingPoint:
    """Best stable operating point at amplitude ``force`` [N] in the (T, D) box ``bounds``,
    under the coil time constant ``time_constant`` [s] (0: the rectangle).

    With ``max_force`` [N]: the greatest V_avg with A_f <= max_force.  With
    ``velocity`` [m/s]: the least A_f with V_avg = velocity.  Exactly one is given.
    """
    if (max_force is None) == (velocity is None):
        raise ValueError("give exactly one of max_force and velocity")
    shooting = ShootingMap(params, time_constant)
    (tlo, thi), (dlo, dhi) = bounds
    grid = attractor_grid(shooting, bounds, force)
    if max_force is not None:
        feasible = [e for e in grid if e.max_force <= max_force and e.stable]
        score = lambda e: e.velocity  # noqa: E731
        kind, level, of, sign = "max_force", max_force, "velocity", 1.0
    else:
        feasible = [e for e in grid if e.stable]
        kind, level, of, sign = "velocity", velocity, "max_force", -1.0
        score = lambda e: -e.max_force  # noqa: E731
    candidates: list[MapEvaluation] = []
    if max_force is not None:
        candidates.extend(feasible)
    seeds = sorted(grid, key=lambda e: abs(_level(e, kind) - level))[:SEEDS]
    for curve in follow_level(shooting, kind, level, force, bounds, seeds):
        stable = [e for e in curve.points if e.stable]
        if not stable:
            continue
        problem = CurveProblem(shooting, kind, level, force, curve.points[0].multiplicity)
        best = problem.locate_extremum(curve, of, sign)
        if best is not None and best.stable:
            candidates.append(best)
        candidates.append(max(stable, key=score))
    if max_force is not None and feasible:
        start = max(feasible, key=score)

        def objective(x):
            period, duty = x[0] * PERIOD_SCALE, x[1]
            if not (tlo <= period <= thi and dlo <= duty <= dhi):
                return 1.0
            ev = _attractor(shooting, period, duty, force)
            if ev is None or ev.max_force > max_force or not ev.stable:
                return 1.0
            return -ev.velocity

        res = minimize(objective, [start.parameters[0] / PERIOD_SCALE, start.parameters[1]], method="Nelder-Mead",
                       options={"xatol": 1e-7, "fatol": 1e-12, "maxiter": 400})
        ev = _attractor(shooting, res.x[0] * PERIOD_SCALE, res.x[1], force)
        if ev is not None and ev.max_force <= max_force and ev.stable:
            candidates.append(ev)
    if max_force is not None:
        candidates = [e for e in candidates if e.max_force <= max_force * (1 + 1e-9)]
    if not candidates:
        raise OrbitError("no stable orbit satisfies the constraint inside the (T, D) range")
    best = max(candidates, key=score)
    return OperatingPoint(float(best.parameters[0]), float(best.parameters[1]), force, best.velocity, best.max_force, best)


def _level(ev: MapEvaluation, kind: str) -> float:
    return ev.max_force if kind == "max_force" else ev.velocity

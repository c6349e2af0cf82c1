"""The model's steady states along a campaign's sweep, at the excitation the bench delivered.

Two curves over the swept range (edge units: ms, -, mN, mm/s): the steady state reached
from rest on a grid, and one branch of periodic orbits continued from the lower end
(pseudo-arclength, exact Jacobian: :mod:`sim_bench.continuation`) with each point's
stability, within a wall-time budget. The branch is what shows an unstable orbit between
two stable ones; when it cannot be followed, ``note`` says why and the from-rest curve
stands alone.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from rig.ports.analysis import Predictor
from sim_bench.continuation.analysis import orbit_from_steady_state
from sim_bench.continuation.branch import Continuation, StepControl
from sim_bench.continuation.shooting import OrbitError, ShootingMap
from sim_bench.params import ModelParams

AXIS_PARAMETERS = {"period_ms": ("period", 1e-3), "duty": ("duty", 1.0), "force_mN": ("force", 1e-3)}
"""swept axis -> (continuation parameter, SI per edge unit)"""
GRID_POINTS = 61
BUDGET_S = 3.0
"""[s] wall time the branch may take"""
CONTROL = StepControl(max_points=400, max_turn=0.3, max_relative_change=0.2)


@dataclass(frozen=True)
class BranchPoint:
    """One periodic orbit of the continued branch (edge units)."""

    value: float
    velocity_mm_s: float
    stable: bool
    multiplicity: int


@dataclass(frozen=True)
class SweepModel:
    """The model along the sweep: ``axis`` varies over ``grid``, the others are ``fixed``
    (edge units); ``force_mN`` and ``time_constant_ms`` are the excitation used."""

    axis: str
    fixed: dict[str, float]
    force_mN: float
    time_constant_ms: float
    grid: list[float]
    velocity_mm_s: list[float | None]
    branches: list[list[BranchPoint]] = field(default_factory=list)
    note: str = ""


def _edge_point(axis: str, value: float, fixed: dict[str, float]) -> tuple[float, float, float]:
    """(T [s], D [-], P_d [N]) of the point with ``axis`` = ``value`` (edge units)."""
    point = {**fixed, axis: value}
    return point["period_ms"] * 1e-3, point["duty"], point["force_mN"] * 1e-3


def _from_rest(predictor: Predictor, axis: str, grid: np.ndarray, fixed: dict[str, float], tau: float) -> list[float | None]:
    out = []
    for value in grid:
        prediction = predictor.predict(*_edge_point(axis, float(value), fixed), tau)
        out.append(float(prediction.velocity) * 1e3 if prediction.converged and np.isfinite(prediction.velocity) else None)
    return out


def _march(shooting: ShootingMap, name: str, lam: np.ndarray, direction: float, bounds_si: tuple[float, float],
           scale: float, deadline: float) -> list[BranchPoint]:
    start = orbit_from_steady_state(shooting, lam)
    cont = Continuation(shooting, name, lam, start.multiplicity)
    points = cont.run(start, direction, bounds_si, CONTROL, stop=lambda _: time.monotonic() > deadline)
    return [BranchPoint(p.value / scale, p.velocity * 1e3, bool(p.stable), start.multiplicity) for p in points]


def continue_branches(params: ModelParams, axis: str, bounds: tuple[float, float], fixed: dict[str, float], tau: float,
                      budget_s: float | None = None) -> tuple[list[list[BranchPoint]], str]:
    """Periodic orbits through the attractor at the lower bound [edge units] followed
    upwards, and through the one at the upper bound followed downwards when the first
    does not get there, within ``budget_s`` [s] in all; and a note ("" when they span
    the range)."""
    name, scale = AXIS_PARAMETERS[axis]
    shooting = ShootingMap(params, tau)
    bounds_si = (bounds[0] * scale, bounds[1] * scale)
    deadline = time.monotonic() + (BUDGET_S if budget_s is None else budget_s)
    branches, failures = [], []
    for end, direction in ((bounds[0], 1.0), (bounds[1], -1.0)):
        if branches and max(p.value for p in branches[0]) >= bounds[1] - 1e-9 * max(abs(bounds[1]), 1.0):
            break
        if time.monotonic() > deadline:
            failures.append("out of time")
            break
        try:
            branches.append(_march(shooting, name, np.array(_edge_point(axis, end, fixed)), direction, bounds_si, scale, deadline))
        except (OrbitError, np.linalg.LinAlgError, ValueError) as error:
            failures.append(f"from {end:.4g}: {error}")
    if not branches:
        return [], f"continuation failed ({'; '.join(failures)}); steady state from rest only"
    covered = sorted({round(p.value, 9) for branch in branches for p in branch})
    gaps = np.diff(covered) if len(covered) > 1 else np.array([bounds[1] - bounds[0]])
    if covered[0] > bounds[0] + 1e-9 or covered[-1] < bounds[1] - 1e-9 or gaps.max() > 0.25 * (bounds[1] - bounds[0]):
        return branches, "continuation covers part of the range" + (f" ({'; '.join(failures)})" if failures else "")
    return branches, ""


def sweep_model(predictor: Predictor, params: ModelParams, axis: str, bounds: tuple[float, float],
                fixed: dict[str, float], force_mN: float, time_constant_ms: float, budget_s: float | None = None) -> SweepModel:
    """Both curves over ``bounds`` of ``axis`` at delivered ``force_mN`` and ``time_constant_ms``;
    ``fixed`` holds the other two axes (its force is replaced by ``force_mN``); the branch
    takes at most ``budget_s`` [s] (default :data:`BUDGET_S`; 0: no branch)."""
    fixed = {**fixed, "force_mN": force_mN} if axis != "force_mN" else dict(fixed)
    tau = time_constant_ms * 1e-3
    grid = np.linspace(bounds[0], bounds[1], GRID_POINTS)
    velocity = _from_rest(predictor, axis, grid, fixed, tau)
    branches, note = continue_branches(params, axis, bounds, fixed, tau, budget_s) if budget_s != 0 else ([], "")
    return SweepModel(axis, fixed, force_mN, time_constant_ms, grid.tolist(), velocity, branches, note)

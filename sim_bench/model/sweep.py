"""One-parameter sweeps of the steady state: from rest and by natural continuation."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from sim_bench.model.steady_state import SteadyState, steady_state
from sim_bench.params import Excitation, ModelParams

SWEEPABLE = ("period", "duty", "force")
BRANCHES = ("rest", "forward", "backward")


@dataclass(frozen=True)
class SolutionTable:
    """Solution measures of many steady states, one array entry per point (SI units)."""

    velocity: np.ndarray
    max_force: np.ndarray
    multiplicity: np.ndarray
    xr_min: np.ndarray
    xr_max: np.ndarray
    touches_k1: np.ndarray
    touches_k2: np.ndarray
    capsule_sticks: np.ndarray
    converged: np.ndarray
    periods: np.ndarray
    residual: np.ndarray

    @classmethod
    def from_states(cls, states: list[SteadyState], shape: tuple[int, ...] | None = None) -> "SolutionTable":
        """Stack the measures of ``states`` (reshaped to ``shape`` when given)."""
        columns = {}
        for f in fields(cls):
            column = np.array([getattr(s, f.name) for s in states])
            columns[f.name] = column.reshape(shape) if shape is not None else column
        return cls(**columns)

    @property
    def impacting(self) -> np.ndarray:
        """True where the orbit touches either constraint."""
        return self.touches_k1 | self.touches_k2


@dataclass(frozen=True)
class SweepResult:
    """A sweep over ``parameter`` (period [s], duty [-] or force [N]) at ``values``.

    ``fixed`` holds the other two excitation values and ``time_constant`` the coil's
    L/R [s]; ``branches`` maps ``rest``
    (every point from rest), ``forward`` (continuation in increasing order of
    ``values``) and ``backward`` (decreasing order) to their solution tables, each
    indexed like ``values``.
    """

    parameter: str
    values: np.ndarray
    fixed: dict[str, float]
    branches: dict[str, SolutionTable]
    time_constant: float = 0.0

    def excitation(self, i: int) -> Excitation:
        """The excitation at point i."""
        return Excitation(**{self.parameter: float(self.values[i])}, **self.fixed, time_constant=self.time_constant)


def _swept(period, duty, force) -> tuple[str, np.ndarray, dict[str, float]]:
    given = {"period": period, "duty": duty, "force": force}
    arrays = [name for name, v in given.items() if np.ndim(v) > 0]
    if len(arrays) != 1:
        raise ValueError(f"exactly one of period, duty, force must be a sequence, got {arrays or 'none'}")
    name = arrays[0]
    values = np.asarray(given[name], dtype=float)
    if values.ndim != 1 or values.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D sequence")
    fixed = {k: float(v) for k, v in given.items() if k != name}
    return name, values, fixed


def sweep(
    params: ModelParams,
    period,
    duty,
    force,
    *,
    time_constant: float = 0.0,
    branches: tuple[str, ...] = BRANCHES,
    progress: Callable[[int], None] | None = None,
    **steady_kwargs,
) -> SweepResult:
    """Steady states along one excitation parameter.

    Exactly one of ``period`` [s], ``duty`` [-], ``force`` [N] is a sequence;
    ``time_constant`` [s] is the coil's L/R (0: the rectangle, see ``Excitation``).
    ``rest`` starts every point from rest; ``forward`` and ``backward`` start each
    point from the previous point's orbit, so coexisting branches show as
    hysteresis.  ``progress(n)`` is called after every n computed points;
    ``steady_kwargs`` go to :func:`steady_state`.
    """
    name, values, fixed = _swept(period, duty, force)
    unknown = set(branches) - set(BRANCHES)
    if unknown:
        raise ValueError(f"unknown branch {sorted(unknown)}; allowed: {', '.join(BRANCHES)}")
    excitations = [Excitation(**{name: float(v)}, **fixed, time_constant=time_constant) for v in values]
    tables = {}
    for branch in branches:
        order = range(len(values)) if branch != "backward" else range(len(values) - 1, -1, -1)
        states: list[SteadyState | None] = [None] * len(values)
        previous = None
        for i in order:
            start = None if branch == "rest" or previous is None else previous.state
            states[i] = previous = steady_state(params, excitations[i], start, **steady_kwargs)
            if progress is not None:
                progress(1)
        tables[branch] = SolutionTable.from_states(states)
    return SweepResult(parameter=name, values=values, fixed=fixed, branches=tables, time_constant=float(time_constant))

"""Steady states over a (period, duty) grid, computed in parallel through an Executor."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np

from sim_bench.model.steady_state import steady_state
from sim_bench.model.sweep import SolutionTable
from sim_bench.params import Excitation, ModelParams


@dataclass(frozen=True)
class MapResult:
    """Steady states on the grid ``duties`` x ``periods`` at one ``force`` [N] and coil
    ``time_constant`` [s].

    ``table`` arrays have shape (len(duties), len(periods)); every point starts from rest.
    """

    periods: np.ndarray
    duties: np.ndarray
    force: float
    table: SolutionTable
    time_constant: float = 0.0


def map_row(
    params: dict, periods: np.ndarray, duty: float, force: float, steady_kwargs: dict, time_constant: float = 0.0
) -> SolutionTable:
    """One duty row of the map, from rest at every period (runs in a worker)."""
    model = ModelParams(**params)
    states = [
        steady_state(
            model, Excitation(period=float(t), duty=duty, force=force, time_constant=time_constant), **steady_kwargs
        )
        for t in periods
    ]
    return SolutionTable.from_states(states)


def map(
    params: ModelParams,
    periods,
    duties,
    force: float,
    *,
    time_constant: float = 0.0,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    **steady_kwargs,
) -> MapResult:
    """Steady states from rest over every (period [s], duty [-]) pair at ``force`` [N]
    and coil ``time_constant`` [s] (0: the rectangle).

    Rows of constant duty are submitted to ``executor`` (any
    ``concurrent.futures.Executor``, e.g. a dask ``Client.get_executor()``); without
    one, a local process pool of ``workers`` processes is used.  ``progress(n)`` is
    called with the number of points each finished row adds.
    """
    periods = np.asarray(periods, dtype=float)
    duties = np.asarray(duties, dtype=float)
    if periods.ndim != 1 or duties.ndim != 1 or periods.size == 0 or duties.size == 0:
        raise ValueError("periods and duties must be non-empty 1-D sequences")
    for t in periods:
        Excitation(period=float(t), duty=float(duties[0]), force=force, time_constant=time_constant)
    for d in duties:
        Excitation(period=float(periods[0]), duty=float(d), force=force, time_constant=time_constant)
    own = executor is None
    pool = ProcessPoolExecutor(max_workers=workers) if own else executor
    rows: list[SolutionTable | None] = [None] * duties.size
    try:
        futures = {
            pool.submit(
                map_row, params.model_dump(), periods, float(d), float(force), steady_kwargs, float(time_constant)
            ): i
            for i, d in enumerate(duties)
        }
        for future in as_completed(futures):
            rows[futures[future]] = future.result()
            if progress is not None:
                progress(periods.size)
    finally:
        if own:
            pool.shutdown(cancel_futures=True)
    stacked = {
        name: np.stack([getattr(row, name) for row in rows])
        for name in SolutionTable.__dataclass_fields__
    }
    return MapResult(
        periods=periods,
        duties=duties,
        force=float(force),
        table=SolutionTable(**stacked),
        time_constant=float(time_constant),
    )

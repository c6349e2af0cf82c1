"""Model band cost: a Monte Carlo band for a 44-trial campaign (11 settings x 200 draws), against simulate.

Each draw is one trial predicted the way it was measured (RL excitation from rest,
V_avg over the window 0.4-1.6 s): :func:`sim_bench.model.window.window_velocity`, which
advances the periods inside one compiled loop, in a pool of ``--workers`` threads (the
kernel releases the GIL). The baseline, measured in the same run on a subset of the
draws, takes the two window ends from :func:`sim_bench.model.simulate.simulate`.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from sim_bench.model.simulate import simulate
from sim_bench.model.window import window_velocity
from sim_bench.params import Excitation, ModelParams

PERIODS_MS = np.linspace(20.0, 70.0, 11)
WINDOW_S = (0.4, 1.6)
TAU_S = 1.3e-3


def _draws(n: int, seed: int) -> list[tuple[ModelParams, Excitation]]:
    rng = np.random.default_rng(seed)
    base = ModelParams()
    out = []
    for period_ms in PERIODS_MS:
        for _ in range(n):
            params = base.model_copy(update={"k": base.k * (1 + 0.02 * rng.standard_normal()),
                                             "mu": base.mu * (1 + 0.03 * rng.standard_normal())})
            force = 7.1e-3 * (1 + 0.01 * rng.standard_normal())
            out.append((params, Excitation(period=period_ms * 1e-3, duty=0.8, force=force, time_constant=TAU_S)))
    return out


def _by_simulate(params: ModelParams, excitation: Excitation) -> float:
    x1 = simulate(params, excitation, WINDOW_S[1]).final_state[2]
    x0 = simulate(params, excitation, WINDOW_S[0]).final_state[2]
    return (x1 - x0) / (WINDOW_S[1] - WINDOW_S[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks band", description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=200, help="draws per setting (default 200)")
    parser.add_argument("--workers", type=int, default=2, help="threads (default 2)")
    args = parser.parse_args(argv)
    draws = _draws(args.draws, 1)
    window_velocity(*draws[0], WINDOW_S)
    _by_simulate(*draws[0])
    started = time.perf_counter()
    with ThreadPoolExecutor(args.workers) as pool:
        band = list(pool.map(lambda d: window_velocity(d[0], d[1], WINDOW_S), draws))
    ours = time.perf_counter() - started
    subset = draws[:: max(1, len(draws) // 110)]
    started = time.perf_counter()
    reference = [_by_simulate(*d) for d in subset]
    baseline = (time.perf_counter() - started) / len(subset) * len(draws)
    agree = max(abs(band[i * max(1, len(draws) // 110)] - r) for i, r in enumerate(reference))
    print(f"band of {len(PERIODS_MS)} settings x {args.draws} draws = {len(draws)} trial predictions: {ours:.2f} s "
          f"on {args.workers} thread(s)")
    print(f"simulate, one thread (from {len(subset)} draws): {baseline:.2f} s; speed-up {baseline / ours:.1f}x; "
          f"largest difference {agree * 1e3:.2e} mm/s")
    return 0

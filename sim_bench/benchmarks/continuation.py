"""Full period continuation T = 20-50 ms at D = 0.8, P_d = 6.8 mN against the 601-point sweep from rest.

Times ``continue_orbits`` (branches, special points located, period-2 branch
switching) and, as the baseline in the same run, the model's 601-point period
sweep from rest over the same range; prints both, their ratio and the special
points found.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sim_bench.continuation.analysis import continue_orbits
from sim_bench.model import sweep
from sim_bench.params import Excitation, ModelParams


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks continuation", description=__doc__)
    parser.add_argument("--repeats", type=int, default=1, help="timing repeats (best is kept)")
    args = parser.parse_args(argv)
    params = ModelParams()
    exc = Excitation(period=0.03, duty=0.8, force=6.8e-3)
    continue_orbits(params, exc, "period", (0.020, 0.021))  # load compiled kernels
    periods = np.linspace(0.020, 0.050, 601)

    best_sweep = best_cont = np.inf
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        sweep(params, periods, 0.8, 6.8e-3, branches=("rest",))
        best_sweep = min(best_sweep, time.perf_counter() - t0)
        t0 = time.perf_counter()
        result = continue_orbits(params, exc, "period", (0.020, 0.050))
        best_cont = min(best_cont, time.perf_counter() - t0)

    n_points = sum(len(b.points) for b in result.branches)
    print(f"601-point sweep from rest (baseline): {best_sweep:8.3f} s")
    print(f"full continuation 20-50 ms:           {best_cont:8.3f} s  ({len(result.branches)} branches, {n_points} orbits)")
    print(f"ratio continuation / sweep:           {best_cont / best_sweep:8.2f}")
    print("special points:")
    for i, sp in result.special_points:
        extra = f" {sp.constraint}" if sp.constraint else ""
        extra += f" +{sp.induced}" if sp.induced else ""
        cond = "-" if sp.condition is None else f"{sp.condition:.1e}"
        print(
            f"  branch {i} (period-{result.branches[i].multiplicity})  {sp.kind + extra:28s} T = {sp.value * 1e3:9.5f} ms"
            f"  V_avg = {sp.point.velocity * 1e3:7.4f} mm/s  A_f = {sp.point.max_force * 1e3:8.3f} mN"
            f"  {'stable  ' if sp.point.stable else 'unstable'}  condition {cond}"
        )
    return 0

"""Closed-form capsule solver against the solve_ivp reference, and the 601-point sweep.

Per steady-state point (from rest) it times our ``steady_state`` and the
event-located ``solve_ivp`` reference (DOP853, rtol 1e-10) at the same points,
prints their agreement on V_avg and A_f and the speed ratio; then it times the
601-point period sweep T = 20:50:0.05 ms at D = 0.8, P_d = 6.8 mN from rest.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sim_bench.benchmarks.ivp_reference import reference_steady_state
from sim_bench.model import steady_state, sweep
from sim_bench.params import Excitation, ModelParams

# (label, parameter overrides, period [s], duty, force [N]) covering the regimes
REGIME_POINTS = (
    ("stationary capsule", {}, 0.020, 0.8, 6.8e-3),
    ("forward sliding, no contact (P2)", {}, 0.0324958, 0.8, 6.8e-3),
    ("contact with k2 (P1)", {}, 0.026839, 0.8, 6.8e-3),
    ("contact with k1 (G1 = 0.2 mm)", {"gap1": 0.2e-3}, 0.050, 0.3, 10e-3),
    ("period-2 orbit", {}, 0.02915, 0.8, 6.8e-3),
    ("backward progression", {}, 0.050, 0.3, 5.8e-3),
)


def _best_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _relative(a: float, b: float, floor: float) -> float:
    return abs(a - b) / max(abs(b), floor)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks model", description=__doc__)
    parser.add_argument("--repeats", type=int, default=5, help="timing repeats of our solver (best is kept)")
    args = parser.parse_args(argv)

    steady_state(ModelParams(), Excitation(period=0.03, duty=0.8, force=6.8e-3))  # load compiled kernels
    ratios = []
    print(f"{'point':34s} {'ours [ms]':>10s} {'ivp [ms]':>10s} {'ratio':>8s} {'dV rel':>9s} {'dA_f rel':>9s}")
    for label, overrides, period, duty, force in REGIME_POINTS:
        params = ModelParams(**overrides)
        ex = Excitation(period=period, duty=duty, force=force)
        ours = steady_state(params, ex)
        t_ours = _best_time(lambda: steady_state(params, ex), args.repeats)
        t0 = time.perf_counter()
        ref = reference_steady_state(params, ex, rtol=1e-10)
        t_ref = time.perf_counter() - t0
        dv = _relative(ours.velocity, ref.velocity, 1e-6)
        da = _relative(ours.max_force, ref.max_force, 1e-9)
        ratios.append(t_ref / t_ours)
        print(f"{label:34s} {t_ours * 1e3:10.3f} {t_ref * 1e3:10.1f} {t_ref / t_ours:8.0f} {dv:9.1e} {da:9.1e}")
    geo = float(np.exp(np.mean(np.log(ratios))))
    print(f"speed-up per steady-state point: geometric mean {geo:.0f}x, min {min(ratios):.0f}x (goal >= 1000x)")

    periods = np.round(np.arange(20.0, 50.0 + 1e-9, 0.05), 10) * 1e-3
    params = ModelParams()
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        result = sweep(params, periods, 0.8, 6.8e-3, branches=("rest",))
        walls.append(time.perf_counter() - t0)
    table = result.branches["rest"]
    print(
        f"601-point sweep from rest (T 20:50:0.05 ms, D 0.8, P_d 6.8 mN): best {min(walls):.3f} s, "
        f"median {statistics.median(walls):.3f} s (goal < 1 s); converged {int(table.converged.sum())}/{periods.size}"
    )
    t0 = time.perf_counter()
    sweep(params, periods, 0.8, 6.8e-3)
    print(f"same sweep with rest, forward and backward branches: {time.perf_counter() - t0:.3f} s")
    return 0

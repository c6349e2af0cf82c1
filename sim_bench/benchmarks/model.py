"""Closed-form capsule solver against the solve_ivp reference, and the 601-point sweep.

Per steady-state point (from rest) it times our ``steady_state`` and the
event-located ``solve_ivp`` reference (DOP853, rtol 1e-10) at the same points,
prints their agreement on V_avg and A_f and the speed ratio; then it times the
601-point period sweep T = 20:50:0.05 ms at D = 0.8, P_d = 6.8 mN from rest.  Last,
the cost of the RL excitation (the bench coil's time constant L/R) relative to the
rectangle, both timed in this process at the same points and over the same sweep.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sim_bench.benchmarks.ivp_reference import reference_steady_state
from sim_bench.coil import CoilDrive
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
    rl_cost(args.repeats, periods)
    return 0


def rl_cost(repeats: int, periods) -> None:
    """Print the RL excitation's solver time relative to the rectangle's: per regime point
    (steady state from rest), for a fixed amount of work (100 forcing periods from rest at
    every 10th sweep period, no closure test) and for the 601-point sweep.  The orbits
    differ, so steady states may take different numbers of periods; the fixed-work ratio
    compares the cost of the same number of forcing periods."""
    tau = CoilDrive().time_constant
    steady_state(ModelParams(), Excitation(period=0.03, duty=0.8, force=6.8e-3, time_constant=tau))
    print(f"RL excitation, tau = L/R = {tau * 1e3:.3f} ms (bench coil), cost relative to the rectangle:")
    print(f"{'point':34s} {'rect [ms]':>10s} {'RL [ms]':>10s} {'ratio':>8s}")
    ratios = []
    for label, overrides, period, duty, force in REGIME_POINTS:
        params = ModelParams(**overrides)
        rect = Excitation(period=period, duty=duty, force=force)
        rl = Excitation(period=period, duty=duty, force=force, time_constant=tau)
        t_rect = _best_time(lambda: steady_state(params, rect), repeats)
        t_rl = _best_time(lambda: steady_state(params, rl), repeats)
        ratios.append(t_rl / t_rect)
        print(f"{label:34s} {t_rect * 1e3:10.3f} {t_rl * 1e3:10.3f} {t_rl / t_rect:8.2f}")
    geo = float(np.exp(np.mean(np.log(ratios))))
    print(f"RL/rectangle per steady-state point: geometric mean {geo:.2f}x, max {max(ratios):.2f}x (goal <= 2x)")
    params = ModelParams()

    def fixed_work(time_constant: float) -> None:
        for period in periods[::10]:
            ex = Excitation(period=float(period), duty=0.8, force=6.8e-3, time_constant=time_constant)
            steady_state(params, ex, max_periods=100, tol=1e-300, accelerate=False)

    t_rect = _best_time(lambda: fixed_work(0.0), 2)
    t_rl = _best_time(lambda: fixed_work(tau), 2)
    print(
        f"100 forcing periods at each of {periods[::10].size} periods (T 20:50:0.5 ms): RL {t_rl:.3f} s / "
        f"rectangle {t_rect:.3f} s = {t_rl / t_rect:.2f}x (goal <= 2x)"
    )

    def run(time_constant: float):
        return sweep(params, periods, 0.8, 6.8e-3, branches=("rest",), time_constant=time_constant).branches["rest"]

    t0 = time.perf_counter()
    rect_sweep = run(0.0)
    t_rect = time.perf_counter() - t0
    t0 = time.perf_counter()
    rl_sweep = run(tau)
    t_rl = time.perf_counter() - t0
    print(
        f"601-point sweep from rest: RL {t_rl:.3f} s ({int(rl_sweep.periods.sum())} periods, converged "
        f"{int(rl_sweep.converged.sum())}/{periods.size}), rectangle {t_rect:.3f} s ({int(rect_sweep.periods.sum())} "
        f"periods, converged {int(rect_sweep.converged.sum())}/{periods.size})"
    )

"""Identification time of a 44-trial campaign against one evaluation of its model, on N workers.

The campaign is the identification check's twin (``rig.checks.identification``: hidden k
74.4 N/m, μ 0.21, Coulomb, no scatter) swept like ``examples/fig15a.toml``: T = 20–70 ms
in 5 ms steps × 4 repeats, 1.6 s each, filmed at 60 fps. It is identified as
``capsule-rig identify`` does by default (both friction laws, the lower BIC kept, a
20-resample bootstrap, 5-fold held-out error) with each ``--free`` set in turn. The
baseline, measured in the same run, is one evaluation of every trial's Coulomb model at
the frames in this process; the ratio says how many of those the identification costs.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from rig.checks.identification import HIDDEN, campaign
    from rig.identification.fit import Problem
    from rig.identification.identified import identify
    from sim_bench.params import ModelParams
    from sim_bench.world import WorldConfig

    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks identification", description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--free", action="append", help="free parameters, comma-separated (repeatable; default k,mu and "
                                                        "k,mu,force_scale)")
    args = parser.parse_args(argv)
    world = WorldConfig(params=HIDDEN, friction="coulomb", falloff="none", scatter=0.0, trial_scatter=0.0)
    trials, _ = campaign(world, np.arange(20.0, 71.0, 5.0), 4, 60.0, 2e-5, 0)
    problem = Problem(tuple(trials), ModelParams(), ("k", "mu"))
    start = problem.start_values() / problem.scales()
    problem.residuals(start)
    began = time.perf_counter()
    for _ in range(3):
        problem.residuals(start)
    evaluation = (time.perf_counter() - began) / 3
    print(f"{len(trials)} trials, {problem.size} frames; one evaluation of every trial's model: {evaluation * 1e3:.1f} ms")
    with ProcessPoolExecutor(args.workers) as pool:
        pool.submit(problem.residuals, start).result()
        for names in args.free or ["k,mu", "k,mu,force_scale"]:
            free = [n.strip() for n in names.split(",") if n.strip()]
            began = time.perf_counter()
            result = identify(trials, ModelParams(), free, pool)
            took = time.perf_counter() - began
            print(f"--free {','.join(free):20s} {took:7.1f} s on {args.workers} workers = {took / evaluation:6.0f} evaluations "
                  f"(goal < 120 s on 2 cores); law {result.friction_law}, converged {result.estimate.converged}")
    return 0

"""Does identification find the twin's hidden values? Recovery, coverage, law choice, time.

The twin's world (``sim_bench.world``) runs each trial directly, as ``rig.adaptive.twin_trial``
does (no ports, no camera): its true capsule displacement at the frames of a camera of
``--fps`` with Gaussian tracker noise of ``--sigma-mm`` stands for the tracked history.
The fit starts from Table 2 with the excitation the world applied.

1. Hidden k 20 % stiffer (74.4 N/m), μ = 0.21, Coulomb, no falloff, no scatter, a period
   sweep of 6 settings × 2 repeats: ``--free k,mu`` within 3 %, 95 % intervals covering.
2. Parameter and trial-to-trial scatter on (3 %): how often the 95 % intervals cover the
   world's own k and μ over ``--seeds`` seeds.
3. Coulomb twin against velocity-law twin, the law left to the BIC: how often it is right.
4. Time of a 44-trial identification (11 periods × 4 repeats, k and μ free, both laws).

    python -m rig.checks.identification [--seeds 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from rig.identification.data import TrialHistory
from rig.identification.identified import identify
from rig.adaptive.twin_trial import START_S
from sim_bench.coil import CoilDrive
from sim_bench.params import Excitation, ModelParams
from sim_bench.world import SquareWaveDrive, World, WorldConfig

HIDDEN = ModelParams(k=74.4, mu=0.21)
PERIODS_MS = (25.0, 30.0, 35.0, 40.0, 50.0, 60.0)
DUTY = 0.8
FORCE = 7.1e-3
DURATION_S = 1.6
SETTLE_S = 0.4


def twin_history(config: WorldConfig, period: float, trial: int, fps: float, sigma: float, rng: np.random.Generator,
                 coil: CoilDrive = CoilDrive()) -> tuple[TrialHistory, World]:
    """One trial of a fresh world of ``config``, as identification sees a tracked trial."""
    pull = abs(float(coil.force_per_amp(config.coil_distance)))
    world = World(config, coil, SquareWaveDrive(period, DUTY, FORCE * coil.coil_resistance / pull, t_start=START_S), 0.0)
    world.reset(START_S)
    world.advance_to(START_S + DURATION_S)
    times = np.arange(0.0, DURATION_S, 1.0 / fps) + 0.5 / fps
    x = world.capsule_position(times + START_S) + rng.normal(0.0, sigma, times.size)
    window = (SETTLE_S, float(times[-1]))
    x0, x1 = world.capsule_position(np.array(window) + START_S)
    tau = coil.time_constant if config.coil_dynamics else 0.0
    excitation = Excitation(period=period, duty=DUTY, force=FORCE, time_constant=tau)
    history = TrialHistory("twin", trial, (period * 1e3, DUTY, FORCE * 1e3), excitation, times, x, np.full(times.size, sigma),
                           window, float((x1 - x0) / (window[1] - window[0])), sigma * np.sqrt(2) / (window[1] - window[0]))
    return history, world


def campaign(config: WorldConfig, periods_ms, repeats: int, fps: float, sigma: float, seed: int):
    """Trials of a period sweep and the world's true k and μ (of its last trial's world)."""
    rng = np.random.default_rng(seed)
    trials, world = [], None
    for period_ms in periods_ms:
        for repeat in range(repeats):
            world_config = config.model_copy(update={"seed": seed * 1000 + len(trials)}) if config.trial_scatter else config
            history, world = twin_history(world_config, period_ms * 1e-3, len(trials), fps, sigma, rng)
            trials.append(history)
    truth = {"k": world.physical.k, "mu": world.physical.static_friction / ((HIDDEN.m_magnet + HIDDEN.m_capsule) * HIDDEN.g)}
    return trials, truth


def _covers(result, truth: dict) -> dict[str, bool]:
    entries = result.to_json()["parameters"]
    return {name: entries[name]["identifiable"] and entries[name]["interval95"][0] <= truth[name] <= entries[name]["interval95"][1]
            for name in truth}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rig.checks.identification", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds of the coverage and law-choice checks (default 20)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--fps", type=float, default=60.0, help="camera frame rate [1/s] (default 60)")
    parser.add_argument("--sigma-mm", type=float, default=0.02, help="tracker noise per frame [mm] (default 0.02)")
    args = parser.parse_args(argv)
    sigma = args.sigma_mm * 1e-3
    plain = WorldConfig(params=HIDDEN, friction="coulomb", falloff="none", scatter=0.0, trial_scatter=0.0)
    with ProcessPoolExecutor(args.workers) as pool:
        trials, truth = campaign(plain, PERIODS_MS, 2, args.fps, sigma, 0)
        result = identify(trials, ModelParams(), ["k", "mu"], pool, friction="coulomb")
        entries = result.to_json()["parameters"]
        for name, value in truth.items():
            entry = entries[name]
            print(f"1. {name}: identified {entry['value']:.5g} ± {entry['uncertainty']:.2g} (95 %: {entry['interval95'][0]:.5g}"
                  f" .. {entry['interval95'][1]:.5g}), hidden {value:.5g}: {abs(entry['value'] / value - 1):.2%} off, "
                  f"covered: {_covers(result, truth)[name]}")

        scattered = plain.model_copy(update={"scatter": 0.03, "trial_scatter": 0.03})
        covered = {"k": 0, "mu": 0}
        for seed in range(args.seeds):
            trials, truth = campaign(scattered.model_copy(update={"seed": seed}), PERIODS_MS, 2, args.fps, sigma, seed)
            for name, inside in _covers(identify(trials, ModelParams(), ["k", "mu"], pool, friction="coulomb", seed=seed),
                                        truth).items():
                covered[name] += inside
        print(f"2. scatter 3 %: 95 % intervals covered k in {covered['k']}/{args.seeds}, mu in {covered['mu']}/{args.seeds} seeds")

        right = 0
        for seed in range(args.seeds):
            law = "coulomb" if seed % 2 == 0 else "velocity"
            world = plain.model_copy(update={"friction": "coulomb" if law == "coulomb" else "velocity-scaled"})
            trials, _ = campaign(world, PERIODS_MS, 2, args.fps, sigma, seed)
            chosen = identify(trials, ModelParams(), ["k", "mu"], pool, bootstrap=0, folds=0, seed=seed).friction_law
            right += chosen == law
        print(f"3. friction law chosen right in {right}/{args.seeds} seeds (half Coulomb twins, half velocity-law twins)")

        trials, _ = campaign(plain, np.arange(20.0, 71.0, 5.0), 4, args.fps, sigma, 0)
        began = time.perf_counter()
        identify(trials, ModelParams(), ["k", "mu"], pool)
        print(f"4. {len(trials)} trials, k and mu free, both laws, bootstrap and 5-fold: "
              f"{time.perf_counter() - began:.1f} s on {args.workers} workers")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

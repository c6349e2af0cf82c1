"""Does identification find the twin's hidden values? Recovery, coverage, law choice.

The twin's world (``sim_bench.world``) runs each campaign's trials directly, one after
another on one world (no ports, no camera): its true capsule displacement at the frames
of a camera of ``--fps`` with Gaussian tracker noise of ``--sigma-mm`` stands for the
tracked history. The fit starts from Table 2 with the excitation the world applied.

1. Hidden k 20 % stiffer (74.4 N/m), μ = 0.21, Coulomb, no falloff, no scatter, a period
   sweep of 6 settings × 2 repeats: ``--free k,mu`` within 3 %, 95 % intervals covering.
2. The world's k, c, μ, k1, k2 scattered by 3 % (one draw per seed) and the friction by 3 %
   from trial to trial: ``--free k,mu --per-trial mu`` with c, k1 and k2 stated uncertain by
   3 %; how often the 95 % intervals cover the world's own k and μ over ``--seeds`` seeds.
3. Coulomb twin against velocity-law twin, the law left to the BIC: how often it is right.

The time of a 44-trial identification is ``python -m sim_bench.benchmarks identification``.

    python -m rig.checks.identification [--seeds 20] [--workers 2]
"""

from __future__ import annotations

import argparse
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
REST_S = 0.2
SCATTER = 0.03


class TrialDrives:
    """Rectangular amplifier outputs one trial after another, each a :class:`SquareWaveDrive`
    of whole cycles; 0 V between them."""

    def __init__(self):
        self.drives: list[SquareWaveDrive] = []

    def segments(self, t0: float, t1: float) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for drive in self.drives:
            end = drive.t_start + drive.cycles * drive.period
            a, b = max(t0, drive.t_start), min(t1, end)
            if a < b:
                out.extend(drive.segments(a, b))
                if b < t1:
                    out.append((b, 0.0))
        return out if out and out[0][0] <= t0 else [(t0, 0.0), *out]


def campaign(config: WorldConfig, periods_ms, repeats: int, fps: float, sigma: float, seed: int,
             coil: CoilDrive = CoilDrive()) -> tuple[list[TrialHistory], dict[str, float]]:
    """A period sweep on one world of ``config``, as identification sees its tracked trials,
    and the world's k [N/m] and μ.

    The trials run one after another, the capsule put back on its start mark at rest between
    them (``World.reset``, which draws each trial's friction factor); each trial's true
    displacement at the frames of a camera of ``fps`` [1/s], with Gaussian tracker noise of
    ``sigma`` [m], stands for its tracked history.
    """
    rng = np.random.default_rng(seed)
    pull = abs(float(coil.force_per_amp(config.coil_distance)))
    drives = TrialDrives()
    world = World(config, coil, drives, 0.0)
    tau = coil.time_constant if config.coil_dynamics else 0.0
    times = np.arange(0.0, DURATION_S, 1.0 / fps) + 0.5 / fps
    window = (SETTLE_S, float(times[-1]))
    trials, start = [], START_S
    for period_ms in periods_ms:
        period = period_ms * 1e-3
        for _ in range(repeats):
            drives.drives.append(SquareWaveDrive(period, DUTY, FORCE * coil.coil_resistance / pull, t_start=start,
                                                 cycles=int(np.ceil(DURATION_S / period))))
            world.reset(start)
            x = world.capsule_position(times + start) + rng.normal(0.0, sigma, times.size)
            x0, x1 = world.capsule_position(np.array(window) + start)
            excitation = Excitation(period=period, duty=DUTY, force=FORCE, time_constant=tau)
            trials.append(TrialHistory("twin", len(trials), (period_ms, DUTY, FORCE * 1e3), excitation, times, x,
                                       np.full(times.size, sigma), window, float((x1 - x0) / (window[1] - window[0])),
                                       sigma * np.sqrt(2) / (window[1] - window[0])))
            start += DURATION_S + REST_S
    physical = world.physical
    return trials, {"k": physical.k, "mu": physical.static_friction / ((physical.m_magnet + physical.m_capsule) * HIDDEN.g)}


def _covers(result, truth: dict) -> dict[str, bool]:
    entries = result.to_json()["parameters"]
    return {name: entries[name]["identifiable"] and entries[name]["interval95"][0] <= truth[name] <= entries[name]["interval95"][1]
            for name in truth}


def _line(result, truth: dict) -> str:
    """Each parameter: identified ± uncertainty, the truth, how far off and whether covered."""
    entries, covered = result.to_json()["parameters"], _covers(result, truth)
    parts = []
    for name, value in truth.items():
        entry = entries[name]
        if not entry["identifiable"]:
            parts.append(f"{name} not identifiable ({entry['reason']})")
            continue
        parts.append(f"{name} {entry['value']:.5g} ± {entry['uncertainty']:.2g} (hidden {value:.5g}, "
                     f"{entry['value'] / value - 1:+.2%}, z = {(entry['value'] - value) / entry['uncertainty']:+.2f}, "
                     f"{'covered' if covered[name] else 'NOT covered'})")
    cut = result.to_json()["predictable"]
    return "; ".join(parts) + f"; {cut['used']}/{cut['residuals']} residuals within the horizon"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rig.checks.identification", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds of the coverage and law-choice checks (default 20)")
    parser.add_argument("--first-seed", type=int, default=0, help="the first of the seeds (default 0), to extend a run")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--fps", type=float, default=60.0, help="camera frame rate [1/s] (default 60)")
    parser.add_argument("--sigma-mm", type=float, default=0.02, help="tracker noise per frame [mm] (default 0.02)")
    args = parser.parse_args(argv)
    sigma = args.sigma_mm * 1e-3
    plain = WorldConfig(params=HIDDEN, friction="coulomb", falloff="none", scatter=0.0, trial_scatter=0.0)
    with ProcessPoolExecutor(args.workers) as pool:
        trials, truth = campaign(plain, PERIODS_MS, 2, args.fps, sigma, 0)
        result = identify(trials, ModelParams(), ["k", "mu"], pool, friction="coulomb")
        print(f"1. no scatter: {_line(result, truth)}", flush=True)

        scattered = plain.model_copy(update={"scatter": SCATTER, "trial_scatter": SCATTER})
        stated = {name: SCATTER * getattr(ModelParams(), name) for name in ("c", "k1", "k2")}
        covered = {"k": 0, "mu": 0, "both": 0}
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            trials, truth = campaign(scattered.model_copy(update={"seed": seed}), PERIODS_MS, 2, args.fps, sigma, seed)
            result = identify(trials, ModelParams(), ["k", "mu"], pool, friction="coulomb", seed=seed, uncertainties=stated,
                              per_trial=["mu"])
            inside = _covers(result, truth)
            for name in truth:
                covered[name] += inside[name]
            covered["both"] += all(inside.values())
            print(f"   seed {seed}: {_line(result, truth)}", flush=True)
        print(f"2. scatter {SCATTER:.0%}: 95 % intervals covered k in {covered['k']}/{args.seeds}, mu in "
              f"{covered['mu']}/{args.seeds}, both in {covered['both']}/{args.seeds} seeds", flush=True)

        right = 0
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            law = "coulomb" if seed % 2 == 0 else "velocity"
            world = plain.model_copy(update={"friction": "coulomb" if law == "coulomb" else "velocity-scaled"})
            trials, _ = campaign(world, PERIODS_MS, 2, args.fps, sigma, seed)
            result = identify(trials, ModelParams(), ["k", "mu"], pool, bootstrap=0, folds=0, seed=seed)
            right += result.friction_law == law
            print(f"   seed {seed}: {law} twin, {result.selection()['evidence']}", flush=True)
        print(f"3. friction law chosen right in {right}/{args.seeds} seeds (half Coulomb twins, half velocity-law twins)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

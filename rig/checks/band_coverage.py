"""Is the model's band honest? How often a trial of the twin falls inside it.

The twin's world with every deliberate deviation off except the coil's RL rise and the
friction's trial-to-trial scatter (``trial_scatter``) runs trials from rest at a few
settings, each trial the capsule put down afresh. The comparison is given the
calibration that states that scatter as the spread of μ; an honest 95 % band holds
about 95 % of the trials' true v_avg over the same window.

    python -m rig.checks.band_coverage [--seeds 20] [--scatter 0.03] [--repeats 4] [--draws 200]
"""

from __future__ import annotations

import argparse
import math

from rig.data.agreement import Calibration, compare_with_model
from rig.engine.plan import TrialSpec
from rig.adaptive.twin_trial import twin_result
from sim_bench.coil import CoilDrive
from sim_bench.params import ModelParams
from sim_bench.world import WorldConfig

PERIODS_MS = (30.0, 40.0, 60.0)
DUTY = 0.8
FORCE = 7.1e-3
DURATION_S = 1.6
SETTLE_S = 0.4


def twin_trials(seed: int, scatter: float, repeats: int, coil: CoilDrive = CoilDrive()) -> list[dict]:
    """Trials of the twin world as ``/trial/result`` rows, their v_avg the world's truth."""
    rows = []
    base = WorldConfig(friction="coulomb", falloff="none", scatter=0.0, trial_scatter=scatter)
    for setting, period_ms in enumerate(PERIODS_MS):
        period = period_ms * 1e-3
        for repeat in range(repeats):
            config = base.model_copy(update={"seed": seed * 1000 + setting * 100 + repeat})
            trial = TrialSpec(index=len(rows), setting=setting, repeat=repeat, period=period, duty=DUTY, force=FORCE,
                              cycles=math.ceil(DURATION_S / period - 1e-9), settle=SETTLE_S, rest=0.0)
            rows.append(twin_result(trial, config, coil))
    return rows


def band_coverage(seeds: range, scatter: float, repeats: int, draws: int) -> tuple[int, int]:
    """(trials inside their setting's 95 % band, trials) over ``seeds``."""
    params = ModelParams()
    calibration = Calibration(params, {}, {"mu": scatter * params.mu})
    inside = total = 0
    for seed in seeds:
        trials = twin_trials(seed, scatter, repeats)
        bands = {s.setting: s.model_band95_mm_s for s in compare_with_model(trials, calibration, draws, seed).settings}
        for trial in trials:
            low, high = bands[trial["setting"]]
            inside += low <= trial["velocity_mm_s"] <= high
            total += 1
    return inside, total


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rig.checks.band_coverage", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="twin seeds (default 20)")
    parser.add_argument("--scatter", type=float, default=0.03, help="relative trial-to-trial friction scatter (default 0.03)")
    parser.add_argument("--repeats", type=int, default=4, help="trials per setting and seed (default 4)")
    parser.add_argument("--draws", type=int, default=200, help="Monte Carlo draws per setting (default 200)")
    args = parser.parse_args(argv)
    inside, total = band_coverage(range(args.seeds), args.scatter, args.repeats, args.draws)
    fraction = inside / total
    sigma = math.sqrt(0.95 * 0.05 / total)
    print(f"95 % model band held {inside} of {total} twin trials ({fraction:.1%}; an honest band: 95 % ± {1.96 * sigma:.1%}) "
          f"at T = {', '.join(f'{p:g}' for p in PERIODS_MS)} ms, D = {DUTY}, P_d = {FORCE * 1e3:g} mN, "
          f"friction scatter {args.scatter:.0%}, {args.seeds} seeds")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

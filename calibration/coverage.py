"""Are the fits' uncertainties honest? Coverage of the 95 % interval on synthetic data.

Each check draws bench data with known truth from :mod:`sim_bench.calibration_data`
(noise, offsets, drift, outliers), runs the fit exactly as on a CSV file, and counts how
often the 95 % interval holds the truth; an honest fit covers it 95 % of the time.

    python -m calibration.coverage [--seeds 100] [--first 0] [CHECK ...]
"""

from __future__ import annotations

import argparse
import hashlib
import math
from dataclasses import dataclass

import numpy as np

from calibration.fits import FITS
from calibration.table import bench_table
from sim_bench.calibration_data import generate
from sim_bench.params import ModelParams

CHECKS: dict[str, tuple[str, dict, dict, str]] = {
    "k": ("spring", {}, {}, "stiffness"),
    "k1": ("spring", {"stiffness": ModelParams().k1}, {"name": "k1"}, "stiffness"),
    "c": ("damping", {}, {"mass": 5e-3}, "damping"),
    "mu": ("friction", {}, {}, "friction"),
    "coil_moment": ("coil", {}, {}, "moment"),
}
"""Check name -> (data kind, generator options, fit options, truth key)."""


@dataclass(frozen=True)
class Coverage:
    """``hits`` of ``trials`` 95 % intervals held the truth; z = (estimate - truth) / uncertainty."""

    name: str
    hits: int
    trials: int
    z_mean: float
    z_sd: float

    @property
    def fraction(self) -> float:
        """hits / trials."""
        return self.hits / self.trials


def coverage(name: str, seeds: range) -> Coverage:
    """Run check ``name`` once per seed."""
    kind, generator_options, fit_options, truth_key = CHECKS[name]
    hits, z = 0, []
    for seed in seeds:
        data = generate(kind, seed=seed, **generator_options)
        rows = np.asarray(data.rows)
        table = bench_table(data.header, rows, f"<{kind} data, seed {seed}>", hashlib.sha256(rows.tobytes()).hexdigest())
        estimate = FITS[kind](table, **fit_options).headline
        truth = data.truth[truth_key]
        low, high = estimate.interval95
        hits += low <= truth <= high
        z.append((estimate.value - truth) / estimate.uncertainty)
    return Coverage(name, hits, len(seeds), float(np.mean(z)), float(np.std(z, ddof=1)))


def main(argv: list[str] | None = None) -> int:
    """Print the coverage of each check; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m calibration.coverage", description=__doc__.split("\n")[0])
    parser.add_argument("checks", nargs="*", metavar="CHECK", help=f"which ({', '.join(CHECKS)}; default all)")
    parser.add_argument("--seeds", type=int, default=100, help="data sets per check (default 100)")
    parser.add_argument("--first", type=int, default=0, help="first seed (default 0)")
    args = parser.parse_args(argv)
    unknown = [name for name in args.checks if name not in CHECKS]
    if unknown:
        parser.error(f"unknown check {unknown[0]!r}, allowed: {', '.join(CHECKS)}")
    if args.seeds < 2:
        parser.error(f"--seeds must be >= 2, got {args.seeds}")
    seeds = range(args.first, args.first + args.seeds)
    print(f"{'check':<12} {'coverage':>9} {'z mean':>7} {'z sd':>6}   (seeds {seeds.start}-{seeds.stop - 1})")
    for name in args.checks or CHECKS:
        result = coverage(name, seeds)
        binomial = math.sqrt(0.95 * 0.05 / result.trials)
        print(f"{name:<12} {result.fraction:>8.1%} {result.z_mean:>7.3f} {result.z_sd:>6.3f}   "
              f"(honest: 95 % ± {binomial:.1%}, z 0 ± 1)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

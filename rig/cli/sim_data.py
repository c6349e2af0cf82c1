"""``capsule-rig sim calibration-data KIND``: synthetic bench calibration data with known truth."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rig.cli.groups import GROUP_HELP, subgroup

COMMANDS = {"sim": GROUP_HELP["sim"]}


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is outside the allowed range >= 0")
    return value


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (allowed: a finite number >= 0)") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is outside the allowed range: a finite number >= 0")
    return value


def _only(kind: str, args: argparse.Namespace, option: str, given: bool) -> str | None:
    """Why ``option`` cannot be used with this kind (None when it can)."""
    return f"{option} applies to {kind} data only" if given and args.kind != kind else None


def _run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from sim_bench.calibration_data import generate
    from sim_bench.params import ModelParams

    for problem in (_only("damping", args, "--dry-friction-mN", args.dry_friction_mN is not None),
                    _only("spring", args, "--nonlinearity", args.nonlinearity is not None),
                    _only("coil", args, "--tared", args.tared)):
        if problem:
            print(f"capsule-rig sim calibration-data: error: {problem}", file=sys.stderr)
            return 2
    options: dict = {}
    if args.kind == "spring" and args.constraint:
        options["stiffness"] = getattr(ModelParams(), args.constraint)
    if args.kind == "friction":
        options["form"] = args.form
    if args.dry_friction_mN is not None:
        options["dry_friction"] = args.dry_friction_mN * 1e-3
    if args.nonlinearity is not None:
        options["nonlinearity"] = args.nonlinearity
    if args.tared:
        options["tare"] = 0.0
    data = generate(args.kind, seed=args.seed, **options)
    try:
        data.write_csv(args.out)
    except OSError as exc:
        print(f"capsule-rig sim calibration-data: error: cannot write {args.out} ({exc.strerror or exc})",
              file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"kind": args.kind, "file": str(args.out), "seed": args.seed, "truth": data.truth}))
    else:
        truth = ", ".join(f"{name} = {value:.6g}" for name, value in data.truth.items())
        print(f"wrote {len(data.rows)} rows of {args.kind} data to {args.out} (truth, SI: {truth})")
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``sim calibration-data``."""
    from sim_bench.calibration_data import FRICTION_FORMS, KINDS

    sim = subgroup(commands, "sim")
    text = "write synthetic bench calibration data (known truth, noise, offsets, drift, outliers) as CSV"
    parser = sim.add_parser("calibration-data", help=text, description=text)
    parser.add_argument("kind", choices=KINDS, help="which bench test")
    parser.add_argument("--out", type=Path, required=True, metavar="FILE.csv", help="CSV file to write")
    parser.add_argument("--seed", type=_seed, help="random seed, >= 0 (default: fresh randomness)")
    parser.add_argument("--constraint", choices=("k1", "k2"),
                        help="spring: test a constraint (Table 2 stiffness) instead of the helical spring")
    parser.add_argument("--form", choices=FRICTION_FORMS, default="angle",
                        help="friction: angle_deg, height_mm+base_mm, or height_mm+slope_mm columns")
    parser.add_argument("--dry-friction-mN", type=_non_negative,
                        help="damping: Coulomb friction on the block [mN] (the decay turns linear; the fit must say so)")
    parser.add_argument("--nonlinearity", type=_non_negative,
                        help="spring: progressive stiffening b, F = k e (1 + b e/e_max) (not one stiffness)")
    parser.add_argument("--tared", action="store_true",
                        help="coil: the balance is tared with the magnet on it (zero and negative readings)")
    parser.add_argument("--json", action="store_true", help="print the truth as one JSON object")
    parser.set_defaults(handler=_run)

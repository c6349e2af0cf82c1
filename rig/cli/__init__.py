"""The ``capsule-rig`` command: one subcommand module per job."""

from __future__ import annotations

import argparse
import importlib
import sys

from rig import software_version

SUBCOMMAND_MODULES: tuple[str, ...] = (
    "rig.cli.model",
    "rig.cli.model_continuation",
    "rig.cli.sim",
    "rig.cli.sim_data",
    "rig.cli.track",
    "rig.cli.run",
    "rig.cli.calibrate",
    "rig.cli.serve",
    "rig.cli.identify",
    "rig.cli.firmware",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand module registered."""
    parser = argparse.ArgumentParser(
        prog="capsule-rig",
        description="Run the vibro-impact capsule bench, its digital twin, tracking and calibration.",
    )
    parser.add_argument("--version", action="version", version=f"capsule-rig {software_version()}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.handler(args, parser) or 0)


if __name__ == "__main__":
    sys.exit(main())

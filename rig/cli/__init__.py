"""The ``capsule-rig`` command: one subcommand module per job.

The subcommand modules import only the standard library when they load. A module that
names its commands in ``COMMANDS`` (command -> one-line help) has its parsers built only
when one of them runs; ``capsule-rig --help`` lists it from ``COMMANDS`` alone, so the
command answers without importing NumPy, SciPy, OpenCV, numba or the web stack. Each
handler imports what its job needs.
"""

from __future__ import annotations

import argparse
import importlib
import sys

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


class _Version(argparse.Action):
    """``--version``: the installed package's version, looked up only when asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from rig import software_version

        print(f"capsule-rig {software_version()}")
        parser.exit()


def _selected(argv: list[str] | None) -> str | None:
    """The command ``argv`` runs (its first word that is not an option), None for all."""
    if argv is None:
        return None
    return next((word for word in argv if not word.startswith("-")), "")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The top-level parser. With ``argv``, only the modules of the command it runs build
    their parsers and the other commands are listed by name and help; without, every
    module builds its parsers."""
    parser = argparse.ArgumentParser(
        prog="capsule-rig",
        description="Run the vibro-impact capsule bench, its digital twin, tracking and calibration.",
    )
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    selected = _selected(argv)
    for name in SUBCOMMAND_MODULES:
        module = importlib.import_module(name)
        lazy = getattr(module, "COMMANDS", None)
        if lazy is None or selected is None or selected in lazy:
            module.register(commands)
            continue
        for command, help in lazy.items():
            if command not in commands.choices:
                commands.add_parser(command, help=help)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    return int(args.handler(args, parser) or 0)


if __name__ == "__main__":
    sys.exit(main())

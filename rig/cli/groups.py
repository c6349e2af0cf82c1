"""Nested command groups (``capsule-rig sim ...``) that several modules add to."""

from __future__ import annotations

import argparse
import weakref

GROUP_HELP = {
    "model": "capsule model: steady states, sweeps, (T, D) maps, path-following and optimisation",
    "sim": "the digital twin: simulated devices and synthetic bench data",
}

_GROUPS: "weakref.WeakKeyDictionary[argparse._SubParsersAction, dict[str, argparse._SubParsersAction]]" = weakref.WeakKeyDictionary()
"""Each parser's groups, kept only as long as the parser itself (an id could be reused)."""


def subgroup(commands: argparse._SubParsersAction, name: str) -> argparse._SubParsersAction:
    """The subcommands of group ``name`` (a key of ``GROUP_HELP``) under ``commands``, created on first use."""
    groups = _GROUPS.setdefault(commands, {})
    if name not in groups:
        help = GROUP_HELP[name]
        parser = commands.add_parser(name, help=help, description=help)
        groups[name] = parser.add_subparsers(dest=f"{name}_command", required=True, metavar="COMMAND")
    return groups[name]

"""``--data DIR``: the one name of the data folder (recordings, run index, reports, token file).

Every command that reads or writes the data folder takes ``--data DIR``, defaulting to
``$CAPSULE_RIG_DATA``, else ``./runs``. Where ``--out`` used to name the data folder it
is kept as a deprecated alias that says so on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "data folder: recordings, run index, reports (default $CAPSULE_RIG_DATA, else ./runs)"


def add_data_option(parser: argparse.ArgumentParser, out_alias: bool = True, help: str = HELP) -> None:
    """``--data DIR`` on ``parser``, with the hidden deprecated alias ``--out DIR`` when ``out_alias``."""
    parser.add_argument("--data", type=Path, metavar="DIR", help=help)
    if out_alias:
        parser.add_argument("--out", dest="data_out_alias", type=Path, metavar="DIR", help=argparse.SUPPRESS)


class DataFolderError(ValueError):
    """``--data`` and its deprecated alias ``--out`` name different folders."""


def data_folder(args: argparse.Namespace, command: str) -> Path:
    """The data folder ``args`` name: ``--data``, else the deprecated ``--out`` (warned about
    on stderr), else ``$CAPSULE_RIG_DATA``, else ``./runs``."""
    from rig.data.store import default_data_dir

    alias = getattr(args, "data_out_alias", None)
    if alias is not None:
        if args.data is not None and args.data != alias:
            raise DataFolderError(f"--data {args.data} and --out {alias} name different data folders; give --data only")
        print(f"capsule-rig {command}: warning: --out for the data folder is deprecated; use --data {alias}",
              file=sys.stderr)
    if args.data is not None:
        return args.data
    return alias if alias is not None else default_data_dir()

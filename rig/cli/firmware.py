"""``capsule-rig firmware flash PORT`` and ``capsule-rig firmware check PORT``: the PWM
board's firmware copied and checked through its MicroPython REPL (mpremote).

Exit codes: 0 the board holds the package's files (and, for ``check``, its firmware
answers ``hello``); 1 a file differs or is missing, could not be compared, or the
handshake failed; 2 nothing could be done (no port, no mpremote, ``flash`` without the
maintenance jumper).
"""

from __future__ import annotations

import argparse
import json
import sys

COMMANDS = {"firmware": "the PWM board's firmware: copy it to the board, check what the board runs"}


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``firmware flash`` and ``firmware check`` to the command parser."""
    group = commands.add_parser("firmware", help=COMMANDS["firmware"], description=COMMANDS["firmware"]
                                + ". Needs mpremote: pip install 'capsule-rig[firmware]'.")
    actions = group.add_subparsers(dest="firmware_command", required=True, metavar="COMMAND")
    flash = actions.add_parser(
        "flash", help="copy the installed firmware package to the board and compare the hashes",
        description="With the maintenance jumper fitted (GP15 to GND at reset), write every file of the installed "
                    "firmware package that the board lacks or holds otherwise (pico_main.py as /main.py, the others in "
                    "/firmware/), then compare the SHA-256 of every file on the board with the package's.")
    check = actions.add_parser(
        "check", help="compare the board's files with the package's, run the hello handshake, report versions",
        description="At the REPL (maintenance jumper fitted): MicroPython's version and the SHA-256 of every firmware "
                    "file against the installed package's, then the protocol started from the REPL for the hello "
                    "handshake (the board serves it until reset). Without the jumper: the handshake only.")
    for parser, handler in ((flash, run_flash), (check, run_check)):
        parser.add_argument("port", help="the board's serial port, e.g. /dev/ttyACM0 or COM5")
        parser.add_argument("--json", action="store_true", help="print one JSON object instead of lines")
        parser.set_defaults(handler=handler)


def _files(board) -> None:
    for file in board.files:
        print(f"  {file.state:<8} {file.remote}")
    for name in board.extra:
        print(f"  {'extra':<8} {name} (not in the package; left as it is)")


def _micropython(port: str, micropython: dict | None) -> str:
    if micropython is None:
        return f"board {port}: MicroPython version unknown"
    return f"board {port}: MicroPython {micropython['version']} ({micropython['machine']})"


def run_flash(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from rig.instruments.firmware_flash import FirmwareToolError, flash

    try:
        report = flash(args.port)
    except FirmwareToolError as error:
        print(f"capsule-rig firmware flash: error: {error}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report.to_json()))
        return 0 if report.ok else 1
    print(_micropython(report.port, report.micropython))
    print(f"wrote {', '.join(report.written)}" if report.written else "every file already as in the package; nothing written")
    _files(report.after)
    if not report.ok:
        print("the board's files do not match the package after writing them", file=sys.stderr)
        return 1
    print(f"next: remove the maintenance jumper and reset the board, or check it now: capsule-rig firmware check {report.port}")
    return 0


def run_check(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from rig.instruments.firmware_flash import FirmwareToolError, check

    try:
        report = check(args.port)
    except FirmwareToolError as error:
        print(f"capsule-rig firmware check: error: {error}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report.to_json()))
        return 0 if report.ok else 1
    print(_micropython(report.port, report.micropython))
    if report.board is None:
        print("files: not compared")
    else:
        _files(report.board)
    hello = report.hello
    if hello is not None:
        print(f"firmware {hello.get('firmware')} {hello.get('version')}, protocol {hello.get('protocol')}, "
              f"clock {hello.get('clock_hz')} Hz")
    for note in report.notes:
        print(f"note: {note}")
    return 0 if report.ok else 1

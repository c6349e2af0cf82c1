"""``capsule-rig sim devices``: the simulated instruments, until Ctrl-C."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from rig.cli.groups import GROUP_HELP, subgroup

COMMANDS = {"sim": GROUP_HELP["sim"]}


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``sim devices``."""
    from sim_bench.devices.function_generator import IDENTITIES as GENERATOR_IDENTITIES

    sim = subgroup(commands, "sim")
    devices = sim.add_parser(
        "devices", help="Start the simulated PWM board, supply and function generator and print where they are.",
        description="Start the simulated PWM board (real firmware), KA3005P supply and SCPI function generator "
                    "in this process and serve them until Ctrl-C. Connect with any serial terminal, e.g. "
                    "'python -m serial.tools.miniterm PATH'.")
    devices.add_argument("--json", action="store_true",
                         help='print {"pwm_board": PATH, "supply": PATH, "function_generator": URL} as the first line')
    devices.add_argument("--generator-dialect", choices=sorted(GENERATOR_IDENTITIES), default="keysight-33500b",
                         help="command set of the simulated function generator (default keysight-33500b)")
    devices.set_defaults(handler=run_devices)


def run_devices(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from sim_bench.devices.simulated_devices import SimulatedDevices

    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    with SimulatedDevices(generator_dialect=args.generator_dialect) as devices:
        if args.json:
            print(json.dumps(devices.paths), flush=True)
        else:
            print(f"PWM board: {devices.board.path}")
            print(f"KA3005P supply: {devices.supply.path}")
            print(f"function generator ({args.generator_dialect}): {devices.function_generator.url} "
                  f"(also {devices.function_generator.path})")
            print("Ctrl-C to stop.", flush=True)
        stop.wait()
    print("simulated devices stopped", file=sys.stderr)
    return 0

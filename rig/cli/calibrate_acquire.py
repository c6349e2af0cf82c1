"""``capsule-rig calibrate coil|damping|friction --acquire``: measure the bench file at the instruments.

The acquisition writes FILE.csv (or continues ``--resume FILE.csv``) row by row; the
command's fit, calibration-file merge and plot then run on it as on any bench file.
Prompts go through ``input()``; Ctrl-C stops with the supply off and the rows so far
in the file, and says how to resume.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

import numpy as np

ACQUIRE_KINDS = ("coil", "damping", "friction")
INTERRUPTED = 130
STOPPED = 1


def _values(unit: str) -> Callable[[str], tuple[float, ...]]:
    """An argparse type: comma-separated numbers or inclusive ``start:stop:step`` ranges [``unit``]."""

    def parse(text: str) -> tuple[float, ...]:
        from rig.cli.model import ArgumentError, parse_values

        try:
            return tuple(float(v) for part in text.split(",") for v in parse_values(part.strip(), unit))
        except ArgumentError as exc:
            raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None

    return parse


def add_acquire_options(parser: argparse.ArgumentParser, kind: str, number) -> None:
    """``--acquire``, ``--resume`` and the instrument options of ``kind``; ``number(unit, low, high, ...)``
    is the range-checked number type of the calibrate command."""
    group = parser.add_argument_group("acquisition at the bench (FILE.csv is written row by row, then fitted)")
    group.add_argument("--acquire", action="store_true", help="measure FILE.csv from the instruments, then fit it")
    group.add_argument("--resume", type=Path, metavar="FILE.csv",
                       help="continue the interrupted acquisition in this file (with its plan), then fit it")
    if kind == "coil":
        from rig.instruments.balance import BALANCE_PROTOCOLS

        group.add_argument("--balance", metavar="URL", help="balance port (/dev/ttyUSB0, socket://host:port)")
        group.add_argument("--balance-protocol", choices=tuple(BALANCE_PROTOCOLS), default="mt-sics",
                           help="balance protocol (default mt-sics)")
        group.add_argument("--balance-baud", type=number("Bd", 300, 921600, integer=True), default=9600,
                           help="balance baud rate (default 9600)")
        group.add_argument("--supply", metavar="URL", help="KA3005P supply port feeding the coil directly")
        group.add_argument("--positions", type=_values("mm"), metavar="MM",
                           help="coil positions [mm] from the balance datum: start:stop:step and/or a,b,c")
        group.add_argument("--currents", type=_values("A"), metavar="A",
                           help="coil currents [A], magnitudes: each is driven in both polarities")
        group.add_argument("--repeats", type=number("", 1, 100, integer=True), default=1,
                           help="readings per position, polarity and current (default 1)")
        group.add_argument("--no-reverse", dest="reverse", action="store_false",
                           help="one polarity only (no lead swaps)")
        group.add_argument("--voltage-limit-V", type=number("V", 0.0, 30.0, low_open=True), default=12.0,
                           help="supply voltage set-point in constant-current drive [V] (default 12)")
        group.add_argument("--stable-timeout-s", type=number("s", 0.0, 600.0, low_open=True), default=20.0,
                           help="longest wait for a stable balance reading [s] (default 20)")
    if kind == "damping":
        from rig.instruments.displacement_sensor import DISPLACEMENT_PROTOCOLS, LENGTH_UNITS_M

        group.add_argument("--sensor", metavar="URL", help="displacement sensor port")
        group.add_argument("--sensor-protocol", choices=DISPLACEMENT_PROTOCOLS, default="stream",
                           help="stream: one number per line at --rate-hz; keyence-lk-g: polled M1 (default stream)")
        group.add_argument("--rate-hz", type=number("Hz", 1.0, 100000.0), default=1000.0,
                           help="the stream's sample rate, or the polling rate [Hz] (default 1000)")
        group.add_argument("--sensor-unit", choices=tuple(LENGTH_UNITS_M), default="mm",
                           help="unit of the streamed numbers (default mm)")
        group.add_argument("--sensor-baud", type=number("Bd", 300, 4000000, integer=True), default=115200,
                           help="sensor baud rate (default 115200)")
        group.add_argument("--decay-fraction", type=number("", 0.001, 0.9), default=0.05,
                           help="stop once the peak-to-peak motion is below this fraction of the first (default 0.05)")
        group.add_argument("--max-duration-s", type=number("s", 0.1, 3600.0), default=30.0,
                           help="longest record after the release [s] (default 30)")
    if kind == "friction":
        from rig.acquire.friction import FORMS

        group.add_argument("--form", choices=tuple(FORMS), default="angle",
                           help="what is read per trial: angle, height and base, or height and slope (default angle)")
        group.add_argument("--tolerance", type=number("", 0.0, 1.0, low_open=True, high_open=True), default=0.01,
                           help="stop once the half-width of mu's 95 %% interval is at most this (default 0.01)")
        group.add_argument("--min-trials", type=number("", 3, 1000, integer=True), default=5,
                           help="trials before the interval is judged (default 5)")
        group.add_argument("--max-trials", type=number("", 3, 1000, integer=True), default=30,
                           help="stop at this many trials (default 30)")


def _target(args: argparse.Namespace) -> tuple[Path, bool]:
    """The CSV to write and whether it is resumed."""
    if args.resume is not None:
        if args.file is not None and args.file != args.resume:
            raise ValueError(f"FILE.csv {args.file} and --resume {args.resume} name different files; give one")
        return args.resume, True
    if args.file is None:
        raise ValueError("name the CSV file to write (FILE.csv), or --resume FILE.csv to continue one")
    return args.file, False


def _require(args: argparse.Namespace, *names: str) -> None:
    for name in names:
        if getattr(args, name) is None:
            raise ValueError(f"--{name.replace('_', '-')} is required with --acquire")


def _coil(args: argparse.Namespace, path: Path, resume: bool, operator) -> None:
    from rig.acquire.coil import CoilAcquisition, CoilPlan, coil_notes, open_coil_log
    from rig.instruments.balance import open_balance
    from rig.instruments.ka3005p import Ka3005pSupply

    _require(args, "balance", "supply")
    plan = None
    if not resume or args.positions is not None or args.currents is not None:
        _require(args, "positions", "currents")
        plan = CoilPlan(tuple(np.asarray(args.positions) * 1e-3), args.currents, args.repeats, args.reverse,
                        args.voltage_limit_V)
    with Ka3005pSupply(args.supply) as supply, \
            open_balance(args.balance, args.balance_protocol, baudrate=args.balance_baud) as balance:
        notes = coil_notes(supply.identity, getattr(balance, "identity", args.balance_protocol))
        log, plan = open_coil_log(path, plan, resume, notes)
        with log:
            CoilAcquisition(plan, supply, balance, operator, log, args.stable_timeout_s).run()


def _damping(args: argparse.Namespace, path: Path, resume: bool, operator) -> None:
    from rig.acquire.damping import DampingPlan, FreeVibrationRecorder, needs_recording, open_damping_log
    from rig.instruments.displacement_sensor import open_displacement_sensor

    _require(args, "sensor")
    plan = DampingPlan(decay_fraction=args.decay_fraction, max_duration_s=args.max_duration_s)
    notes = [f"free vibration, vibrating mass {args.mass_g:g} g, {args.sensor_protocol} sensor at {args.rate_hz:g} Hz"]
    with open_damping_log(path, plan, resume, notes) as log:
        if not needs_recording(log):
            operator.say(f"{path}: the record is complete ({len(log.rows)} samples)")
            return
        sensor = open_displacement_sensor(args.sensor, args.sensor_protocol, args.rate_hz, args.sensor_unit,
                                          args.sensor_baud)
        try:
            FreeVibrationRecorder(sensor, log, operator, plan).run()
        finally:
            sensor.close()


def _friction(args: argparse.Namespace, path: Path, resume: bool, operator) -> None:
    from rig.acquire.friction import FrictionPlan, TiltTrials, open_friction_log

    plan = FrictionPlan(args.form, args.tolerance, args.min_trials, args.max_trials)
    log, plan = open_friction_log(path, plan, resume, ["tilt test, one row per trial, read at the onset of sliding"])
    with log:
        TiltTrials(plan, operator, log).run()


ACQUISITIONS = {"coil": _coil, "damping": _damping, "friction": _friction}


def acquire(args: argparse.Namespace, fail: Callable[[argparse.Namespace, str], int]) -> int | None:
    """Run the acquisition of ``args.kind``; None when FILE.csv (``args.file``) is ready to fit,
    else the exit status after ``fail`` has said why."""
    from rig.acquire.coil import CoilPlanError, SupplyNotSwitchedOff
    from rig.acquire.damping import NoRelease
    from rig.acquire.data_log import DataLogError
    from rig.acquire.operator import AcquisitionStopped, ConsoleOperator
    from rig.instruments.errors import InstrumentError

    try:
        path, resume = _target(args)
    except ValueError as exc:
        return fail(args, str(exc))
    def said(what: str, supply_off: bool = args.kind == "coil") -> str:
        """``what``, then that the supply is off and where the rows are, when there are any."""
        parts = [what] + (["supply output off"] if supply_off else [])
        if path.exists():
            parts.append(f"the rows so far are in {path}; continue with --resume {path}")
        return "; ".join(parts)

    try:
        ACQUISITIONS[args.kind](args, path, resume, ConsoleOperator())
    except KeyboardInterrupt:
        fail(args, said("interrupted"))
        return INTERRUPTED
    except AcquisitionStopped as exc:
        fail(args, said(str(exc)))
        return STOPPED
    except (DataLogError, CoilPlanError, NoRelease, ValueError) as exc:
        return fail(args, str(exc))
    except SupplyNotSwitchedOff as exc:
        return fail(args, said(str(exc), supply_off=False))
    except InstrumentError as exc:
        return fail(args, said(str(exc)))
    args.file = path
    return None

"""``capsule-rig calibrate ...``: bench fits, the calibration file, the coil voltage for a force.

The calibration package (scipy, matplotlib) is imported by the handlers and the parsers
are built only when ``calibrate`` runs, so that other commands do not pay for them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

COMMANDS = {"calibrate": "fit bench calibration data; show the calibration file"}
DEFAULT_FILE = Path("calibration.json")
PLOT_FORMATS = (".png", ".pdf", ".svg")


def _fail(args: argparse.Namespace, message: str) -> int:
    print(f"capsule-rig calibrate {args.calibrate_command}: error: {message}", file=sys.stderr)
    return 2


class _OneLineParser(argparse.ArgumentParser):
    """A parser whose errors are one line naming the option (no usage block)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message.removeprefix('argument ')}\n")


def _number(unit: str, low: float = -math.inf, high: float = math.inf, low_open: bool = False,
            high_open: bool = False, field: str | None = None, integer: bool = False):
    """An argparse type: a finite number (an integer when ``integer``) in the range given,
    or in that of :class:`calibration.options.FitOptions` field ``field``."""

    def parse(text: str) -> float:
        from calibration.options import FitOptions
        from calibration.quantities import Range

        allowed = FitOptions.allowed(field) if field else Range(low, high, low_open, high_open)
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(f"{text} is not {kind} (allowed: {allowed.text(unit)})") from None
        reason = allowed.problem(value, unit)
        if reason is not None:
            raise argparse.ArgumentTypeError(reason)
        return value

    return parse


def _plot_path(text: str) -> Path:
    path = Path(text)
    if path.suffix.lower() not in PLOT_FORMATS:
        raise argparse.ArgumentTypeError(f"{text!r}: the plot format must be one of {', '.join(PLOT_FORMATS)}")
    return path


def _fit_options(args: argparse.Namespace) -> dict:
    """The fit's keyword options in SI from the command's user-unit options."""
    from calibration import CalibrationError
    from calibration.options import FitOptions

    given = {name: getattr(args, name) for name in FitOptions.model_fields if getattr(args, name, None) is not None}
    try:
        # argparse has already checked every value against its allowed range
        return FitOptions.model_construct(**given).for_kind(args.kind)
    except ValueError as exc:
        raise CalibrationError(str(exc)) from None


def _print_budget(name: str, budget: dict) -> None:
    """One line per value whose budget has type-B terms: type A, each term, combined."""
    if not budget["type_b"]:
        return
    terms = ", ".join(f"{label} {u:.3g}" for label, u in budget["type_b"].items())
    print(f"  budget of {name} [{budget['unit']}]: type A {budget['type_a']:.3g}, {terms}; "
          f"combined {budget['combined']:.3g}")


def _print_result(result) -> None:
    head = result.headline
    low, high = head.interval95
    unit = "" if head.unit == "1" else f" {head.unit}"
    print(f"{head.text()}   (95 %: {low:.6g} … {high:.6g}{unit})")
    if head.spread is not None:
        print(f"  spread of one trial (standard deviation): {head.spread:.6g}{unit}")
    print(f"  adequate: {'true' if result.adequate else 'false'}"
          f"{'' if result.adequate else ' (' + result.details['adequacy_reason'] + ')'}")
    for note in result.notes:
        print(f"  {note}")
    for estimate in result.estimates[1:]:
        print(f"  {estimate.text()}   [{estimate.method or 'fitted'}]")
    for (a, b), r in result.correlations.items():
        print(f"  correlation({a}, {b}) = {r:.4f}")
    for name, budget in result.details.get("uncertainty_budget", {}).items():
        _print_budget(name, budget)
    for key, value in result.details.items():
        if key in ("adequate", "adequacy_reason", "spread"):
            continue
        if isinstance(value, float):
            print(f"  {key}: {value:.6g}")
        elif isinstance(value, (int, str, bool)):
            print(f"  {key}: {value}")


def _run_fit(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from calibration import CalibrationError, CalibrationFile, fit_file

    if args.acquire or args.resume is not None:
        from rig.cli.calibrate_acquire import acquire

        status = acquire(args, _fail)
        if status is not None:
            return status
    elif args.file is None:
        from rig.cli.calibrate_acquire import ACQUIRE_KINDS

        hint = " (or --acquire to measure it at the bench)" if args.kind in ACQUIRE_KINDS else ""
        return _fail(args, f"FILE.csv is required{hint}")
    try:
        result = fit_file(args.kind, args.file, **_fit_options(args))
        if args.out is not None:
            existing = CalibrationFile.load(args.out) if args.out.exists() else CalibrationFile.nominal()
            existing.with_result(result).save(args.out)
        if args.plot is not None:
            result.plot(args.plot)
    except (CalibrationError, OSError) as exc:
        return _fail(args, str(exc))
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        _print_result(result)
        if args.out is not None:
            print(f"saved to {args.out}")
        if args.plot is not None:
            print(f"plot written to {args.plot}")
    return 0


def _run_show(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from calibration import CalibrationError, CalibrationFile
    from calibration.result import format_value

    path = args.file
    try:
        if path is None and not DEFAULT_FILE.exists():
            calibration = CalibrationFile.nominal()
        else:
            calibration = CalibrationFile.load(path or DEFAULT_FILE)
    except CalibrationError as exc:
        return _fail(args, str(exc))
    if args.json:
        print(calibration.model_dump_json(exclude_none=True))
        return 0
    if calibration.is_nominal:
        print("no calibration file: nominal values (paper Table 2, nominal bench coil)")
        for name, value in calibration.model_params().model_dump().items():
            print(f"  {name:<12} {value:g}")
        return 0
    print(f"{path or DEFAULT_FILE}  (format {calibration.format} v{calibration.version}, "
          f"updated {calibration.updated.isoformat(timespec='seconds') if calibration.updated else '-'})")
    for row in calibration.rows():
        source = f"{Path(row['source_file']).name} sha256:{row['source_sha256'][:12]}" if row["source_file"] else "-"
        extra = "" if row["spread"] is None else f"  spread {row['spread']:.3g}"
        extra += "" if row["adequate"] is not False else "  [adequate: false]"
        print(f"  {row['name']:<22} {format_value(row['value'], row['uncertainty']):>28} {'' if row['unit'] == '1' else row['unit']:<6} "
              f"{row['date'][:10]}  {source}  {row['method']}{extra}")
    return 0


def _run_voltage(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from calibration import CalibrationError, CalibrationFile
    from calibration.coil import check_drive, supply_voltage
    from sim_bench.coil import NOMINAL_MAGNET_POSITION

    try:
        calibration = CalibrationFile.load_or_nominal(args.file)
        drive = check_drive(calibration.coil())
        position = (args.magnet_position_mm * 1e-3 if args.magnet_position_mm is not None
                    else calibration.magnet_position(NOMINAL_MAGNET_POSITION))
        on_time = args.period_ms * 1e-3 * args.duty
        voltage = supply_voltage(drive, args.force_mN * 1e-3, position, on_time_s=on_time,
                                 period_s=args.period_ms * 1e-3, basis=args.basis)
    except (CalibrationError, ValueError) as exc:
        return _fail(args, str(exc))
    current = voltage / drive.coil_resistance
    if args.json:
        print(json.dumps({"voltage_V": voltage, "final_current_A": current, "position_m": position,
                          "force_mN": args.force_mN, "basis": args.basis, "nominal": calibration.is_nominal}))
    else:
        print(f"{voltage:.3f} V for {args.force_mN:g} mN at {position * 1e3:g} mm "
              f"({args.basis} over the on-phase {on_time * 1e3:g} ms; final current {current * 1e3:.1f} mA, "
              f"L/R = {drive.time_constant * 1e3:.2f} ms){'  [nominal coil]' if calibration.is_nominal else ''}")
    return 0


def _instrument_options(parser: argparse.ArgumentParser, kind: str) -> None:
    """The type-B options (instrument resolution and accuracy) that apply to ``kind``."""
    from calibration.options import INSTRUMENT_OPTIONS

    group = parser.add_argument_group("instruments (type-B uncertainty: resolution r -> r/sqrt 12, "
                                      "accuracy +-a -> a/sqrt 3)")
    for option, (_, _, kinds, text) in INSTRUMENT_OPTIONS.items():
        if kind in kinds:
            unit = option.rsplit("_", 1)[1].replace("percent", "%")
            group.add_argument("--" + option.replace("_", "-"),
                               dest=option, type=_number(unit, field=option), help=text.replace("%", "%%"))


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``calibrate spring|damping|friction|coil|show|voltage`` (coil, damping and friction
    also ``--acquire`` at the bench, :mod:`rig.cli.calibrate_acquire`)."""
    from rig.cli.calibrate_acquire import ACQUIRE_KINDS, add_acquire_options
    from sim_bench.coil import AxialMagnet

    group = commands.add_parser(
        "calibrate", help=COMMANDS["calibrate"],
        description="Fit bench calibration data (CSV with unit-suffixed headers) and manage the calibration file.",
    ).add_subparsers(dest="calibrate_command", required=True, metavar="COMMAND", parser_class=_OneLineParser)
    helps = {
        "spring": "stiffness k, k1 or k2 from a force-deflection test (displacement, force[, time])",
        "damping": "damping c from a free-vibration test (time, displacement) by the logarithmic decrement",
        "friction": "friction mu from tilt trials (angle, or height and base, or height and slope)",
        "coil": "coil force model from balance readings (position, current, mass[, voltage])",
    }
    for kind, text in helps.items():
        parser = group.add_parser(kind, help=text, description=text)
        parser.add_argument("file", type=Path, metavar="FILE.csv", nargs="?",
                            help="bench data (with --acquire: the file to write)")
        parser.add_argument("--out", type=Path, help="merge the result into this calibration file (JSON)")
        parser.add_argument("--plot", type=_plot_path, help="write the lab-notebook plot here (PNG, PDF, SVG)")
        parser.add_argument("--json", action="store_true", help="print one JSON object")
        if kind == "spring":
            parser.add_argument("--name", choices=("k", "k1", "k2"), default="k",
                                help="which stiffness this test measures (default k, the helical spring)")
        if kind == "damping":
            parser.add_argument("--mass-g", type=_number("g", field="mass_g"), required=True, help="vibrating mass [g]")
            parser.add_argument("--mass-uncertainty-g", type=_number("g", field="mass_uncertainty_g"), default=0.0,
                                help="standard uncertainty of the mass [g] (default 0)")
        if kind == "coil":
            parser.add_argument("--inner-radius-mm", type=_number("mm", field="inner_radius_mm"), help="winding inner radius [mm]")
            parser.add_argument("--outer-radius-mm", type=_number("mm", field="outer_radius_mm"), help="winding outer radius [mm]")
            parser.add_argument("--length-mm", type=_number("mm", field="length_mm"), help="winding length [mm]")
            parser.add_argument("--turns", type=_number("", field="turns", integer=True), help="number of turns (default 912)")
            parser.add_argument("--magnet-length-mm", type=_number("mm", field="magnet_length_mm"), default=AxialMagnet().length * 1e3,
                                help="length of the magnetised body [mm] (0: point dipole)")
            parser.add_argument("--resistance-ohm", type=_number("ohm", field="resistance_ohm"),
                                help="measured coil resistance [ohm] (used when the file has no voltage column)")
            parser.add_argument("--inductance-mH", type=_number("mH", field="inductance_mH"), help="measured coil inductance [mH]")
            parser.add_argument("--magnet-position-mm", type=_number("mm", field="magnet_position_mm"),
                                help="magnet position in the capsule on the bench [mm], balance datum")
            parser.add_argument("--amplifier-drop-V", type=_number("V", field="amplifier_drop_V"),
                                help="supply voltage the power amplifier loses at the drive current [V]")
        _instrument_options(parser, kind)
        if kind in ACQUIRE_KINDS:
            add_acquire_options(parser, kind, _number)
        parser.set_defaults(handler=_run_fit, kind=kind, acquire=False, resume=None)

    show = group.add_parser("show", help="print the calibration file", description="Print the calibration file.")
    show.add_argument("file", type=Path, nargs="?", help=f"calibration file (default ./{DEFAULT_FILE})")
    show.add_argument("--json", action="store_true", help="print the file as JSON")
    show.set_defaults(handler=_run_show)

    voltage = group.add_parser(
        "voltage", help="supply voltage for a wanted force P_d",
        description="Supply voltage for a wanted force P_d at the magnet's position, RL rise included.",
    )
    voltage.add_argument("file", type=Path, nargs="?", help="calibration file (default: nominal coil)")
    voltage.add_argument("--force-mN", type=_number("mN", 0.0, low_open=True), required=True, help="wanted force P_d [mN]")
    voltage.add_argument("--period-ms", type=_number("ms", 0.0, low_open=True), required=True, help="excitation period T [ms]")
    voltage.add_argument("--duty", type=_number("", 0.0, 1.0, True, True), required=True, help="duty cycle D (0 < D < 1)")
    voltage.add_argument("--magnet-position-mm", type=_number("mm", field="magnet_position_mm"), help="magnet position [mm] (default: calibrated)")
    voltage.add_argument("--basis", choices=("mean", "final"), default="mean",
                         help="mean: force averaged over the on-phase (default); final: settled force")
    voltage.add_argument("--json", action="store_true", help="print one JSON object")
    voltage.set_defaults(handler=_run_voltage)

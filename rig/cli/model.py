"""``capsule-rig model point|sweep|map``: the capsule model from the command line."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from rig.cli.groups import GROUP_HELP, subgroup
from rig.cli.ranges import FORM, ArgumentError, parse_number, parse_span

COMMANDS = {"model": GROUP_HELP["model"]}


def parse_values(text: str, name: str, allow_range: bool = True):
    """One number, or an inclusive ``start:stop:step`` range, as an array."""
    import numpy as np

    if not allow_range and ":" in text:
        raise ArgumentError(f"{name}: expected one number, got the range {text!r}")
    span = parse_span(text, name)
    return np.array([float(text)] if span is None else span.grid())


def check_excitation(name: str, values) -> None:
    """Range checks of the values of one excitation argument (user units)."""
    for v in values:
        if name == "--period-ms" and not v > 0:
            raise ArgumentError(f"--period-ms: {v:g} must be > 0 ms")
        if name == "--duty" and not 0 < v < 1:
            raise ArgumentError(f"--duty: {v:g} outside the allowed range (0, 1)")
        if name == "--force-mN" and v < 0:
            raise ArgumentError(f"--force-mN: {v:g} must be >= 0 mN")


def excitation_values(args, ranges: tuple[str, ...]) -> dict:
    """Validated period_ms, duty, force_mN arrays from the arguments; only those named
    in ``ranges`` may be a start:stop:step range."""
    values = {}
    for option, attr in (("--period-ms", "period_ms"), ("--duty", "duty"), ("--force-mN", "force_mN")):
        arr = parse_values(getattr(args, attr), option, allow_range=attr in ranges)
        check_excitation(option, arr)
        values[attr] = arr
    return values


def time_constant(args) -> float:
    """The coil time constant L/R [s] from ``--time-constant-ms`` (0: the rectangle)."""
    value = parse_number(args.time_constant_ms, "--time-constant-ms")
    if value < 0:
        raise ArgumentError(f"--time-constant-ms: {value:g} must be >= 0 ms")
    return value * 1e-3


def load_params(path: str | None):
    """ModelParams from ``--params`` (Table 2 when None)."""
    from pydantic import ValidationError

    from sim_bench.params import ModelParams

    if path is None:
        return ModelParams()
    try:
        return ModelParams.load(path)
    except FileNotFoundError:
        raise ArgumentError(f"--params: no such file {path!r}") from None
    except json.JSONDecodeError as exc:
        raise ArgumentError(f"--params: {path!r} is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(x) for x in err["loc"]) or "?"
        raise ArgumentError(f"--params: field {field!r} = {err.get('input')!r}: {err['msg']}") from None
    except (OSError, TypeError, AttributeError) as exc:
        raise ArgumentError(f"--params: cannot read {path!r}: {exc}") from None


def _check_output(path: str | None, option: str) -> None:
    if path is not None and not Path(path).resolve().parent.is_dir():
        raise ArgumentError(f"{option}: directory of {path!r} does not exist")


def _progress_bar(total: int, args):
    """A progress bar on stderr, shown only when stderr is a terminal and not ``--no-progress``."""
    from tqdm import tqdm

    return tqdm(total=total, unit="pt", file=sys.stderr, disable=args.no_progress or not sys.stderr.isatty(),
                dynamic_ncols=True)


def _bool(v) -> str:
    return "true" if bool(v) else "false"


def point_record(state, period_ms: float, duty: float, force_mN: float) -> dict:
    """The JSON / CSV record of one steady state, in user units."""
    return {
        "period_ms": period_ms,
        "duty": duty,
        "force_mN": force_mN,
        "velocity_mm_s": state.velocity * 1e3,
        "max_force_mN": state.max_force * 1e3,
        "period_multiplicity": state.multiplicity,
        "touches_k1": state.touches_k1,
        "touches_k2": state.touches_k2,
        "capsule_sticks": state.capsule_sticks,
        "converged": state.converged,
        "xr_min_mm": state.xr_min * 1e3,
        "xr_max_mm": state.xr_max * 1e3,
        "periods": state.periods,
        "residual": state.residual,
    }


def run_point(args, parser) -> int:
    """``model point``: one steady state."""
    from sim_bench.model import steady_state
    from sim_bench.params import Excitation

    values = excitation_values(args, ranges=())
    tau = time_constant(args)
    params = load_params(args.params)
    period_ms, duty, force_mN = (float(values[k][0]) for k in ("period_ms", "duty", "force_mN"))
    state = steady_state(
        params, Excitation(period=period_ms * 1e-3, duty=duty, force=force_mN * 1e-3, time_constant=tau)
    )
    record = point_record(state, period_ms, duty, force_mN)
    if args.json:
        print(json.dumps(record))
    else:
        print(f"T = {period_ms:g} ms, D = {duty:g}, P_d = {force_mN:g} mN")
        print(f"V_avg = {record['velocity_mm_s']:.6g} mm/s, A_f = {record['max_force_mN']:.6g} mN")
        print(
            f"period-{state.multiplicity} orbit, touches k1: {_bool(state.touches_k1)}, "
            f"touches k2: {_bool(state.touches_k2)}, capsule sticks: {_bool(state.capsule_sticks)}"
        )
        status = "converged" if state.converged else f"NOT converged: {state.message}"
        print(f"{status} after {state.periods} periods (residual {state.residual:.2e})")
    return 0


STATE_COLUMNS = (
    "period_ms",
    "duty",
    "force_mN",
    "velocity_mm_s",
    "max_force_mN",
    "period_multiplicity",
    "touches_k1",
    "touches_k2",
    "capsule_sticks",
)
"""The columns every sweep and map row starts with (see ``_state_cells``)."""
SWEEP_COLUMNS = ("branch", *STATE_COLUMNS, "converged", "xr_min_mm", "xr_max_mm")
MAP_COLUMNS = (*STATE_COLUMNS, "impacting", "converged")
# SI parameter name -> (user-edge name, factor from SI, axis label)
USER_UNITS = {
    "period": ("period_ms", 1e3, "period T [ms]"),
    "duty": ("duty", 1.0, "duty D [-]"),
    "force": ("force_mN", 1e3, "force P_d [mN]"),
}


def _write_csv(path: str, columns, rows) -> None:
    import numpy as np

    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow(_bool(v) if isinstance(v, (bool, np.bool_)) else v for v in row)


def _state_cells(period_s: float, duty: float, force_N: float, table, index) -> tuple:
    """The STATE_COLUMNS cells of point ``index`` of a solution ``table``, in user units."""
    return (
        repr(round(float(period_s) * 1e3, 12)),
        repr(round(float(duty), 12)),
        repr(round(float(force_N) * 1e3, 12)),
        repr(float(table.velocity[index] * 1e3)),
        repr(float(table.max_force[index] * 1e3)),
        int(table.multiplicity[index]),
        bool(table.touches_k1[index]),
        bool(table.touches_k2[index]),
        bool(table.capsule_sticks[index]),
    )


def sweep_rows(result):
    """CSV rows (SWEEP_COLUMNS order) of a sweep, per branch and point."""
    for branch, table in result.branches.items():
        for i in range(result.values.size):
            ex = result.excitation(i)
            yield (
                branch,
                *_state_cells(ex.period, ex.duty, ex.force, table, i),
                bool(table.converged[i]),
                repr(float(table.xr_min[i] * 1e3)),
                repr(float(table.xr_max[i] * 1e3)),
            )


def plot_sweep(result, path: str) -> None:
    """V_avg and A_f against the swept parameter, one series per branch (cf. Fig. 3a-b)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, scale, label = USER_UNITS[result.parameter]
    x = result.values * scale
    styles = {
        "rest": dict(ls="none", marker="o", ms=2.5, color="tab:blue"),
        "forward": dict(ls="-", lw=1.2, color="tab:orange"),
        "backward": dict(ls="--", lw=1.2, color="tab:green"),
    }
    fig, (ax_v, ax_f) = plt.subplots(2, 1, sharex=True, figsize=(7, 6), constrained_layout=True)
    for branch, table in result.branches.items():
        ax_v.plot(x, table.velocity * 1e3, label=branch, **styles[branch])
        ax_f.plot(x, table.max_force * 1e3, label=branch, **styles[branch])
    ax_v.set_ylabel("V_avg [mm/s]")
    ax_f.set_ylabel("A_f [mN]")
    ax_f.set_xlabel(label)
    fixed = ", ".join(
        f"{USER_UNITS[k][0]} = {v * USER_UNITS[k][1]:g}" for k, v in result.fixed.items()
    )
    ax_v.set_title(f"Steady states, {fixed}")
    for ax in (ax_v, ax_f):
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_sweep(args, parser) -> int:
    """``model sweep``: one swept excitation parameter, three branches."""
    import numpy as np

    from sim_bench.model import sweep

    values = excitation_values(args, ranges=SWEEP_RANGES)
    ranged = [k for k, v in values.items() if v.size > 1 or ":" in getattr(args, k)]
    if len(ranged) != 1:
        raise ArgumentError(
            "--period-ms/--duty/--force-mN: exactly one must be a start:stop:step range, "
            f"got {len(ranged)}"
        )
    tau = time_constant(args)
    branches = tuple(b.strip() for b in args.branches.split(",") if b.strip())
    bad = [b for b in branches if b not in ("rest", "forward", "backward")]
    if bad or not branches:
        raise ArgumentError(f"--branches: {args.branches!r}; allowed: rest, forward, backward")
    _check_output(args.out, "--out")
    _check_output(args.plot, "--plot")
    params = load_params(args.params)
    key = ranged[0]
    si = {"period": values["period_ms"] * 1e-3, "duty": values["duty"], "force": values["force_mN"] * 1e-3}
    swept = {"period_ms": "period", "duty": "duty", "force_mN": "force"}[key]
    kwargs = {name: (v if name == swept else float(v[0])) for name, v in si.items()}
    n_points = values[key].size
    with _progress_bar(n_points * len(branches), args) as bar:
        result = sweep(params, branches=branches, progress=bar.update, time_constant=tau, **kwargs)
    if args.out:
        _write_csv(args.out, SWEEP_COLUMNS, sweep_rows(result))
    if args.plot:
        plot_sweep(result, args.plot)
    rest = result.branches[branches[0]]
    best = int(np.nanargmax(rest.velocity))
    print(
        f"{n_points} points x {len(branches)} branches; fastest on {branches[0]}: "
        f"{rest.velocity[best] * 1e3:.4g} mm/s at {USER_UNITS[result.parameter][0]} = "
        f"{result.values[best] * USER_UNITS[result.parameter][1]:g}; "
        f"not converged: {sum(int((~t.converged).sum()) for t in result.branches.values())}"
    )
    return 0


def map_rows(result):
    """CSV rows (MAP_COLUMNS order), duty-major."""
    t = result.table
    for i, duty in enumerate(result.duties):
        for j, period in enumerate(result.periods):
            yield (
                *_state_cells(period, duty, result.force, t, (i, j)),
                bool(t.impacting[i, j]),
                bool(t.converged[i, j]),
            )


def plot_map(result, path: str) -> None:
    """V_avg and A_f heat maps over (T, D) with the impacting / non-impacting boundary."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.table
    x = result.periods * 1e3
    y = result.duties
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True, sharey=True)
    panels = ((t.velocity * 1e3, "V_avg [mm/s]", "RdBu_r"), (t.max_force * 1e3, "A_f [mN]", "viridis"))
    for ax, (data, label, cmap) in zip(axes, panels):
        if cmap == "RdBu_r":
            lim = float(np.nanmax(np.abs(data))) or 1.0
            mesh = ax.pcolormesh(x, y, data, shading="nearest", cmap=cmap, vmin=-lim, vmax=lim)
        else:
            mesh = ax.pcolormesh(x, y, data, shading="nearest", cmap=cmap)
        fig.colorbar(mesh, ax=ax, label=label)
        impacting = t.impacting.astype(float)
        if x.size > 1 and y.size > 1 and 0 < impacting.mean() < 1:
            ax.contour(x, y, impacting, levels=[0.5], colors="k", linewidths=1.5)
        ax.set_xlabel("period T [ms]")
        ax.set_title(f"{label.split(' ')[0]} at P_d = {result.force * 1e3:g} mN (black: impact boundary)")
    axes[0].set_ylabel("duty D [-]")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _executor(args):
    if args.dask is None:
        return None, None
    try:
        from dask.distributed import Client
    except ImportError:
        raise ArgumentError("--dask: dask.distributed is not installed (install capsule-rig[dask])") from None
    try:
        client = Client(args.dask, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ArgumentError(f"--dask: cannot connect to {args.dask!r}: {exc}") from None
    return client, client.get_executor()


def run_map(args, parser) -> int:
    """``model map``: steady states over a (period, duty) grid."""
    import numpy as np

    from sim_bench.model import map as model_map

    values = excitation_values(args, ranges=MAP_RANGES)
    periods, duties, force = values["period_ms"], values["duty"], values["force_mN"]
    tau = time_constant(args)
    workers = None
    if args.workers is not None:
        if not args.workers.isdigit() or int(args.workers) < 1:
            raise ArgumentError(f"--workers: {args.workers!r} must be a whole number >= 1")
        workers = int(args.workers)
    _check_output(args.out, "--out")
    _check_output(args.plot, "--plot")
    params = load_params(args.params)
    client, executor = _executor(args)
    try:
        with _progress_bar(periods.size * duties.size, args) as bar:
            result = model_map(
                params, periods * 1e-3, duties, float(force[0]) * 1e-3, time_constant=tau,
                executor=executor, workers=workers, progress=bar.update,
            )
    finally:
        if client is not None:
            client.close()
    if args.out:
        _write_csv(args.out, MAP_COLUMNS, map_rows(result))
    if args.plot:
        plot_map(result, args.plot)
    t = result.table
    print(
        f"{duties.size} x {periods.size} map; V_avg {np.nanmin(t.velocity) * 1e3:.4g} .. "
        f"{np.nanmax(t.velocity) * 1e3:.4g} mm/s; impacting {int(t.impacting.sum())} points; "
        f"not converged: {int((~t.converged).sum())}"
    )
    return 0


def _guarded(handler):
    def run(args, parser) -> int:
        try:
            return handler(args, parser)
        except ArgumentError as exc:
            print(f"capsule-rig model {args.model_command}: error: {exc}", file=sys.stderr)
            return 2

    return run


def excitation_arguments(
    p: argparse.ArgumentParser, ranged: tuple[str, ...] = (), range_form: str = FORM
) -> None:
    """Add --period-ms, --duty, --force-mN, --time-constant-ms and --params to ``p``; the help
    of the options whose attribute is in ``ranged`` says they also take a ``range_form`` range."""

    def what(attr: str) -> str:
        return f"value or {range_form}" if attr in ranged else "value"

    p.add_argument("--period-ms", required=True, metavar="T", help=f"excitation period [ms] ({what('period_ms')})")
    p.add_argument("--duty", required=True, metavar="D", help=f"duty cycle in (0, 1) ({what('duty')})")
    p.add_argument("--force-mN", required=True, metavar="P", help=f"force amplitude P_d [mN] ({what('force_mN')})")
    p.add_argument(
        "--time-constant-ms", default="0", metavar="TAU",
        help="coil time constant L/R [ms]: the force follows the RL current and --force-mN is its settled value "
        "(default 0: the paper's rectangle)",
    )
    p.add_argument("--params", metavar="FILE", help="model parameter or calibration file (JSON); Table 2 otherwise")


def _output_arguments(p: argparse.ArgumentParser, rows: str, plot: str) -> None:
    """Add --out (CSV, one row per ``rows``), --plot (PNG of ``plot``) and --no-progress."""
    p.add_argument("--out", metavar="CSV", help=f"write one row per {rows}")
    p.add_argument("--plot", metavar="PNG", help=plot)
    p.add_argument("--no-progress", action="store_true", help="no progress bar (there is none when stderr is not a terminal)")


SWEEP_RANGES = ("period_ms", "duty", "force_mN")
MAP_RANGES = ("period_ms", "duty")


def register(commands) -> None:
    """Add ``model point``, ``model sweep`` and ``model map``."""
    group = subgroup(commands, "model")

    point = group.add_parser("point", help="steady state at one (T, D, P_d)", description="Steady state of the capsule model from rest.")
    excitation_arguments(point)
    point.add_argument("--json", action="store_true", help="print one JSON object")
    point.set_defaults(handler=_guarded(run_point))

    sweep = group.add_parser(
        "sweep",
        help="steady states along T, D or P_d (rest, forward and backward continuation)",
        description="Exactly one of --period-ms, --duty, --force-mN is a start:stop:step range (stop included).",
    )
    excitation_arguments(sweep, SWEEP_RANGES)
    sweep.add_argument("--branches", default="rest,forward,backward", help="comma-separated subset of rest,forward,backward")
    _output_arguments(sweep, "point and branch", "plot V_avg and A_f against the swept parameter")
    sweep.set_defaults(handler=_guarded(run_sweep))

    grid = group.add_parser(
        "map",
        help="steady states over a (T, D) grid, in parallel",
        description="--period-ms and --duty are values or start:stop:step ranges; every point starts from rest.",
    )
    excitation_arguments(grid, MAP_RANGES)
    workers = grid.add_mutually_exclusive_group()
    workers.add_argument("--workers", metavar="N", help="local worker processes (default: one per core)")
    workers.add_argument("--dask", metavar="ADDRESS", help="dask.distributed scheduler address, e.g. tcp://host:8786")
    _output_arguments(grid, "grid point", "V_avg and A_f heat maps with the impact boundary")
    grid.set_defaults(handler=_guarded(run_map))

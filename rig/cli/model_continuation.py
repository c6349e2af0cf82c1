"""``capsule-rig model continue|curve|optimise``: path-following of the capsule's periodic orbits."""

from __future__ import annotations

import csv
import json

from rig.cli.groups import GROUP_HELP, subgroup
from rig.cli.model import (
    USER_UNITS,
    _check_output,
    _guarded,
    check_excitation,
    excitation_arguments,
    load_params,
    time_constant,
)
from rig.cli.ranges import OPTIONAL_STEP_FORM, ArgumentError, parse_number, parse_span

COMMANDS = {"model": GROUP_HELP["model"]}

EDGE = {name: (edge_name, factor) for name, (edge_name, factor, _) in USER_UNITS.items()}
"""SI parameter name -> (user-edge name, factor from SI)."""
OPTIONS = {"period": "--period-ms", "duty": "--duty", "force": "--force-mN"}

BRANCH_COLUMNS = (
    "branch", "multiplicity", "period_ms", "duty", "force_mN", "velocity_mm_s", "max_force_mN",
    "xr_min_mm", "xr_max_mm", "stable", "multiplier_max_abs", "multipliers", "modes",
)


def _interval(text: str, option: str):
    """(lo, hi) of an interval ``lo:hi``, or (value, None) for one number."""
    span = parse_span(text, option, step_required=False)
    if span is None:
        return parse_number(text, option), None
    if span.step is not None:
        raise ArgumentError(f"{option}: {text!r} is an interval lo:hi, without a step")
    return span.start, span.stop


def _excitation(args):
    """(free parameter name, (lo, hi) SI, largest step SI or None, Excitation) from
    --period-ms/--duty/--force-mN."""
    from sim_bench.params import Excitation

    values, free = {}, []
    for name, attr in (("period", "period_ms"), ("duty", "duty"), ("force", "force_mN")):
        text = getattr(args, attr)
        span = parse_span(text, OPTIONS[name], step_required=False)
        given = [parse_number(text, OPTIONS[name])] if span is None else [span.start, span.stop]
        check_excitation(OPTIONS[name], given)
        scale = EDGE[name][1]
        values[name] = given[0] / scale
        if span is not None:
            free.append((name, (span.start / scale, span.stop / scale), None if span.step is None else span.step / scale))
    if len(free) != 1:
        raise ArgumentError(
            f"--period-ms/--duty/--force-mN: exactly one must be a range {OPTIONAL_STEP_FORM}, got {len(free)}"
        )
    name, bounds, step = free[0]
    tau = time_constant(args)
    excitation = Excitation(period=values["period"], duty=values["duty"], force=values["force"], time_constant=tau)
    return name, bounds, step, excitation


def _edge_values(ev) -> dict:
    """An orbit's (T, D, P_d), V_avg and A_f in edge units (ms, -, mN, mm/s, mN)."""
    return {
        "period_ms": float(ev.parameters[0]) * 1e3,
        "duty": float(ev.parameters[1]),
        "force_mN": float(ev.parameters[2]) * 1e3,
        "velocity_mm_s": ev.velocity * 1e3,
        "max_force_mN": ev.max_force * 1e3,
    }


def special_record(sp, parameter: str) -> dict:
    """JSON object of one special point (edge units)."""
    name, scale = EDGE[parameter]
    ev = sp.point.evaluation
    rec = {
        "kind": sp.kind,
        name: sp.value * scale,
        **_edge_values(ev),
        "stable": sp.point.stable,
        "multiplicity": ev.multiplicity,
        "multipliers": [[float(m.real), float(m.imag)] for m in ev.multipliers],
        "condition": sp.condition,
    }
    if sp.kind == "grazing":
        rec["constraint"] = sp.constraint
    if sp.induced is not None:
        rec["induced"] = sp.induced
        rec["multiplier_jump"] = [[[float(m.real), float(m.imag)] for m in side] for side in sp.multiplier_jump]
    return rec


def _write_branches(result, path: str) -> None:
    from sim_bench.model.modes import mode_name

    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(BRANCH_COLUMNS)
        for i, br in enumerate(result.branches):
            for p in br.points:
                ev = p.evaluation
                mu = ev.multipliers
                w.writerow([
                    i, ev.multiplicity, ev.parameters[0] * 1e3, ev.parameters[1], ev.parameters[2] * 1e3,
                    ev.velocity * 1e3, ev.max_force * 1e3, ev.xr_min * 1e3, ev.xr_max * 1e3,
                    "true" if p.stable else "false", float(max(abs(m) for m in mu)),
                    " ".join(f"{m.real:.9g}{m.imag:+.9g}j" for m in mu),
                    " ".join(mode_name(c).replace(" ", "") for c in ev.modes),
                ])


LABELS = {"grazing": "G", "fold": "F", "period_doubling": "PD", "stick_boundary": "S", "mode_change": "M"}


def plot_branches(result, path: str) -> None:
    """Fig. 3 style: V_avg and A_f against the parameter, solid stable, dashed unstable, labelled points."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name, scale = EDGE[result.parameter]
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labelled: set[int] = set()
    for br in result.branches:
        x = np.array([p.value * scale for p in br.points])
        v = np.array([p.velocity * 1e3 for p in br.points])
        f = np.array([p.max_force * 1e3 for p in br.points])
        st = np.array([p.stable for p in br.points])
        colour = colours[(br.multiplicity.bit_length() - 1) % len(colours)]
        for ax, y in ((axes[0], v), (axes[1], f)):
            for stable, style in ((True, "-"), (False, "--")):
                yy = np.where(st == stable, y, np.nan)
                label = None
                if ax is axes[0] and stable and br.multiplicity not in labelled:
                    label = f"period-{br.multiplicity}"
                    labelled.add(br.multiplicity)
                ax.plot(x, yy, style, color=colour, lw=1.4, label=label)
    for _, sp in result.special_points:
        x = sp.value * scale
        for ax, y in ((axes[0], sp.point.velocity * 1e3), (axes[1], sp.point.max_force * 1e3)):
            ax.plot([x], [y], "o", ms=4, color="k")
            if sp.kind != "mode_change":
                text = LABELS[sp.kind] + (f"({sp.constraint})" if sp.constraint else "")
                ax.annotate(text + (f"+{LABELS[sp.induced]}" if sp.induced else ""), (x, y),
                            textcoords="offset points", xytext=(3, 4), fontsize=7)
    axes[0].set_ylabel("V_avg [mm/s]")
    axes[1].set_ylabel("A_f [mN]")
    axes[1].set_xlabel(name)
    axes[0].legend(fontsize=8)
    axes[0].set_title("Periodic orbits: solid stable, dashed unstable; G grazing, F fold, PD period doubling, S stick boundary")
    axes[0].title.set_fontsize(8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _step_control(parameter: str, step: float | None):
    """The continuation's step rule, its steps keeping the parameter within ``step`` [SI]
    between branch points when given."""
    from dataclasses import replace

    from sim_bench.continuation.branch import PARAMETER_SCALES, StepControl

    default = StepControl()
    if step is None:
        return default
    largest = step / PARAMETER_SCALES[parameter]
    if not largest > default.minimum:
        raise ArgumentError(f"{OPTIONS[parameter]}: step {step * EDGE[parameter][1]:g} is below the continuation's "
                            f"smallest step {default.minimum * PARAMETER_SCALES[parameter] * EDGE[parameter][1]:g}")
    return replace(default, initial=min(default.initial, largest), maximum=min(default.maximum, largest))


def run_continue(args, parser) -> int:
    from sim_bench.continuation.analysis import continue_orbits
    from sim_bench.continuation.shooting import OrbitError

    parameter, bounds, step, exc = _excitation(args)
    _check_output(args.out, "--out")
    _check_output(args.plot, "--plot")
    if args.max_multiplicity < 1:
        raise ArgumentError(f"--max-multiplicity: {args.max_multiplicity} must be >= 1")
    control = _step_control(parameter, step)
    params = load_params(args.params)
    try:
        result = continue_orbits(params, exc, parameter, bounds, max_multiplicity=args.max_multiplicity,
                                 control=control)
    except OrbitError as exc_:
        raise ArgumentError(f"{OPTIONS[parameter]}: no periodic orbit to start the branch from ({exc_})") from None
    if args.out:
        _write_branches(result, args.out)
    if args.plot:
        plot_branches(result, args.plot)
    records = [special_record(sp, parameter) | {"branch": i} for i, sp in result.special_points]
    if args.json:
        print(json.dumps(records, indent=2))
    else:
        name, scale = EDGE[parameter]
        for r in records:
            extra = f" ({r['constraint']})" if "constraint" in r else ""
            extra += f" inducing {r['induced']}" if "induced" in r else ""
            print(f"{r['kind']}{extra}: {name} = {r[name]:.6f}, V_avg = {r['velocity_mm_s']:.4f} mm/s, "
                  f"A_f = {r['max_force_mN']:.4f} mN, {'stable' if r['stable'] else 'unstable'}")
    return 0


def _box(args):
    lo, hi = _interval(args.period_range_ms, "--period-range-ms")
    dlo, dhi = _interval(args.duty_range, "--duty-range")
    if hi is None or dhi is None:
        raise ArgumentError("--period-range-ms and --duty-range take lo:hi")
    if not lo > 0:
        raise ArgumentError(f"--period-range-ms: {lo:g} must be > 0 ms")
    if not (0 < dlo and dhi < 1):
        raise ArgumentError(f"--duty-range: {args.duty_range!r} must lie inside (0, 1)")
    return (lo * 1e-3, hi * 1e-3), (dlo, dhi)


def _orbit_record(ev) -> dict:
    """JSON object of one orbit (edge units) with its stability."""
    return _edge_values(ev) | {"stable": ev.stable}


def _curve_rows(curves) -> list[dict]:
    return [_orbit_record(e) | {"curve": i} for i, c in enumerate(curves) for e in c.points]


def plot_curves(curves, path: str, title: str, extrema=()) -> None:
    """The curves in the (T, D) plane (paper Figs. 5-7 style), optima marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for i, c in enumerate(curves):
        t = [e.parameters[0] * 1e3 for e in c.points]
        d = [e.parameters[1] for e in c.points]
        ax.plot(t, d, "-", lw=1.4, label=f"curve {i} (period-{c.points[0].multiplicity})")
    for e in extrema:
        ax.plot([e.parameters[0] * 1e3], [e.parameters[1]], "k*", ms=10)
        ax.annotate(f"{e.velocity * 1e3:.3f} mm/s, {e.max_force * 1e3:.3f} mN", (e.parameters[0] * 1e3, e.parameters[1]),
                    textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set_xlabel("period_ms")
    ax.set_ylabel("duty")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_curve(args, parser) -> int:
    import numpy as np

    from sim_bench.continuation.analysis import continue_orbits, orbit_from_steady_state
    from sim_bench.continuation.curves import CurveProblem, follow_level, follow_special_points
    from sim_bench.continuation.optimise import attractor_grid
    from sim_bench.continuation.shooting import OrbitError, ShootingMap
    from sim_bench.params import Excitation

    force = parse_number(args.force_mN, "--force-mN")
    check_excitation("--force-mN", [force])
    box = _box(args)
    _check_output(args.out, "--out")
    _check_output(args.plot, "--plot")
    params = load_params(args.params)
    shooting = ShootingMap(params)
    extrema = []
    if args.kind in ("grazing", "fold"):
        duty = parse_number(args.duty, "--duty")
        check_excitation("--duty", [duty])
        line = continue_orbits(params, Excitation(period=box[0][0], duty=duty, force=force * 1e-3), "period", box[0])
        curves = follow_special_points(shooting, line, args.kind, box, args.constraint)
        if not curves:
            raise ArgumentError(f"--kind: no {args.kind} point on the period continuation at duty {duty:g} to start from")
        title = f"{args.kind} curves" + (f" ({args.constraint})" if args.kind == "grazing" else "")
    else:
        if args.value is None:
            raise ArgumentError(f"--value: required for --kind {args.kind} ({'mN' if args.kind == 'force' else 'mm/s'})")
        value = parse_number(args.value, "--value") * 1e-3
        kind = "max_force" if args.kind == "force" else "velocity"
        if args.start_period_ms is not None or args.start_duty is not None:
            if args.start_period_ms is None or args.start_duty is None:
                raise ArgumentError("--start-period-ms and --start-duty go together")
            start_t = parse_number(args.start_period_ms, "--start-period-ms")
            start_d = parse_number(args.start_duty, "--start-duty")
            if not start_t > 0:
                raise ArgumentError(f"--start-period-ms: {start_t:g} must be > 0 ms")
            if not 0 < start_d < 1:
                raise ArgumentError(f"--start-duty: {start_d:g} outside the allowed range (0, 1)")
            try:
                seeds = [orbit_from_steady_state(shooting, np.array([start_t * 1e-3, start_d, force * 1e-3]))]
            except OrbitError as exc:
                raise ArgumentError(f"--start-period-ms/--start-duty: no steady orbit there ({exc})") from None
        else:
            grid = attractor_grid(shooting, box, force * 1e-3, shape=(13, 9))
            seeds = sorted(grid, key=lambda e: abs((e.max_force if kind == "max_force" else e.velocity) - value))[:5]
        curves = follow_level(shooting, kind, value, force * 1e-3, box, seeds)
        if not curves:
            raise ArgumentError(f"--value: no {args.kind} = {args.value} curve found near the start orbits")
        of, sign = ("velocity", 1.0) if kind == "max_force" else ("max_force", -1.0)
        for curve in curves:
            problem = CurveProblem(shooting, kind, value, force * 1e-3, curve.points[0].multiplicity)
            best = problem.locate_extremum(curve, of, sign)
            if best is not None:
                extrema.append(best)
        title = f"iso-{'A_f' if kind == 'max_force' else 'V_avg'} = {args.value}"
    rows = _curve_rows(curves)
    if args.out:
        with open(args.out, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if args.plot:
        plot_curves(curves, args.plot, title, extrema)
    out = {
        "kind": args.kind,
        "curves": [{"points": len(c.points), "multiplicity": c.points[0].multiplicity, "closed": c.closed} for c in curves],
    }
    if extrema:
        out["extremum"] = _orbit_record(max(extrema, key=lambda e: e.velocity) if args.kind == "force"
                                        else min(extrema, key=lambda e: e.max_force))
    if args.json:
        out["points"] = rows
    print(json.dumps(out, indent=2))
    return 0


def run_optimise(args, parser) -> int:
    from sim_bench.continuation.optimise import optimise
    from sim_bench.continuation.shooting import OrbitError

    if (args.max_force_mN is None) == (args.velocity_mm_s is None):
        raise ArgumentError("give exactly one of --max-force-mN and --velocity-mm-s")
    force = parse_number(args.force_mN, "--force-mN")
    check_excitation("--force-mN", [force])
    box = _box(args)
    cap = vel = None
    if args.max_force_mN is not None:
        cap = parse_number(args.max_force_mN, "--max-force-mN")
        if not cap > 0:
            raise ArgumentError(f"--max-force-mN: {cap:g} must be > 0 mN")
        cap *= 1e-3
    else:
        vel = parse_number(args.velocity_mm_s, "--velocity-mm-s") * 1e-3
    try:
        best = optimise(load_params(args.params), force * 1e-3, max_force=cap, velocity=vel, bounds=box)
    except OrbitError as exc:
        raise ArgumentError(f"{'--max-force-mN' if cap is not None else '--velocity-mm-s'}: {exc}") from None
    print(json.dumps(_orbit_record(best.orbit), indent=2))
    return 0


def _box_arguments(p) -> None:
    p.add_argument("--force-mN", default="6.8", metavar="P", help="force amplitude P_d [mN] (default 6.8)")
    p.add_argument("--period-range-ms", default="20:80", metavar="LO:HI", help="period range [ms] (default 20:80)")
    p.add_argument("--duty-range", default="0.1:0.9", metavar="LO:HI", help="duty range (default 0.1:0.9)")
    p.add_argument("--params", metavar="FILE", help="model parameter or calibration file (JSON); Table 2 otherwise")


def register(commands) -> None:
    """Add ``model continue``, ``model curve`` and ``model optimise``."""
    group = subgroup(commands, "model")

    cont = group.add_parser(
        "continue",
        help="bifurcation diagram: periodic orbits continued in T, D or P_d",
        description="Exactly one of --period-ms, --duty, --force-mN is a range start:stop[:step]: the branch is "
        "followed from start to stop, with the parameter changing by at most step between points when a step is given.",
    )
    excitation_arguments(cont, ("period_ms", "duty", "force_mN"), range_form=OPTIONAL_STEP_FORM)
    cont.add_argument("--max-multiplicity", type=int, default=4, help="follow period doublings up to this period")
    cont.add_argument("--out", metavar="CSV", help="one row per branch point")
    cont.add_argument("--plot", metavar="PNG", help="V_avg and A_f bifurcation diagram")
    cont.add_argument("--json", action="store_true", help="print the special points as a JSON list")
    cont.set_defaults(handler=_guarded(run_continue))

    curve = group.add_parser(
        "curve",
        help="two-parameter curves in (T, D): grazing, fold, iso-A_f or iso-V_avg",
        description="grazing/fold: followed from the points a period continuation at --duty finds; "
        "force/velocity: the level curve --value through --start-period-ms/--start-duty (or the nearest grid orbit), "
        "with the fastest (force) or gentlest (velocity) orbit on it located.",
    )
    curve.add_argument("--kind", required=True, choices=("grazing", "fold", "force", "velocity"))
    curve.add_argument("--value", metavar="X", help="A_f [mN] for force, V_avg [mm/s] for velocity")
    curve.add_argument("--constraint", choices=("k1", "k2"), default="k2", help="grazing constraint (default k2)")
    curve.add_argument("--duty", default="0.8", metavar="D", help="duty of the period continuation that seeds grazing/fold curves")
    curve.add_argument("--start-period-ms", metavar="T", help="period of the orbit an iso curve starts near [ms]")
    curve.add_argument("--start-duty", metavar="D", help="duty of that orbit")
    _box_arguments(curve)
    curve.add_argument("--out", metavar="CSV", help="one row per curve point")
    curve.add_argument("--plot", metavar="PNG", help="the curves in the (T, D) plane")
    curve.add_argument("--json", action="store_true", help="include every curve point in the JSON output")
    curve.set_defaults(handler=_guarded(run_curve))

    opt = group.add_parser("optimise", help="best (T, D): max V_avg under an A_f cap, or least A_f for a V_avg")
    target = opt.add_mutually_exclusive_group(required=True)
    target.add_argument("--max-force-mN", metavar="F", help="cap on A_f [mN]; maximise V_avg")
    target.add_argument("--velocity-mm-s", metavar="V", help="wanted V_avg [mm/s]; minimise A_f")
    _box_arguments(opt)
    opt.set_defaults(handler=_guarded(run_optimise))

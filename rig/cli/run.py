"""``capsule-rig run``, ``capsule-rig demo`` and ``capsule-rig runs list|show|export|compare|layout``."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from rig.cli.data_folder import DataFolderError, add_data_option, data_folder

COMMANDS = {
    "run": "run a campaign plan on the bench or the twin",
    "demo": "run the Fig. 15a period sweep on the digital twin",
    "runs": "recorded campaigns: list, show, export, compare, layout",
}
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
DEMO_PLAN = "fig15a.toml"
EXIT_STATES = {"completed": 0, "failed": 1, "aborted": 3}


def _error(message: str) -> int:
    print(f"capsule-rig: error: {message}", file=sys.stderr)
    return 2


class ProgressPrinter:
    """One line per trial: the setting when it starts, its result when it ends."""

    def __init__(self, total: int, stream=sys.stdout):
        self.total = total
        self.stream = stream
        self.live = stream.isatty()
        self._lock = threading.Lock()

    def __call__(self, event) -> None:
        """Print what the campaign event (``rig.engine.events.CampaignEvent``) says."""
        d = event.data
        with self._lock:
            if event.kind == "trial_started":
                self._head = (f"trial {d['trial']:>3} ({d['trial'] + 1}/{self.total})  T = {d['period_ms']:6.2f} ms  D = {d['duty']:.3f}  "
                              f"P_d = {d['force_mN']:5.2f} mN  ({d['voltage_V']:.2f} V)")
                self._write(self._head + "  running", final=False)
            elif event.kind == "preparing":
                if d["elapsed_s"] is None:
                    self._write(f"preparing: {d['step']} …", final=not self.live)
                else:
                    self._write(f"preparing: {d['step']} ready in {d['elapsed_s']:.1f} s", final=True)
            elif event.kind == "trial_progress" and self.live:
                self._write(f"{self._head}  {d['elapsed_s']:4.1f}/{d['duration_s']:.1f} s", final=False)
            elif event.kind == "trial_finished":
                if d["status"] == "ok":
                    tail = (f"v = {d['velocity_mm_s']:6.2f} ± {d['velocity_uncertainty_mm_s']:.2f} mm/s  "
                            f"model {d['model_velocity_mm_s']:6.2f} mm/s")
                else:
                    tail = f"{d['status'].upper()}: {d['message']}"
                self._write(f"{getattr(self, '_head', 'trial')}  {tail}", final=True)
            elif event.kind == "fault":
                self._write(f"FAULT: {d.get('message')}", final=True)

    def _write(self, text: str, final: bool) -> None:
        if self.live:
            self.stream.write("\r\x1b[K" + text + ("\n" if final else ""))
        elif final:
            self.stream.write(text + "\n")
        self.stream.flush()


def _result_table(results: list[dict]) -> str:
    head = (f"{'trial':>5} {'rep':>3} {'T [ms]':>8} {'D':>6} {'P_d [mN]':>8} {'v [mm/s]':>9} {'± [mm/s]':>8} {'model':>7} "
            f"{'impact':>6} {'seen':>4}  status")
    lines = [head]
    for r in results:
        def num(key, fmt):
            return format(r[key], fmt) if r.get(key) is not None else "–"

        def flag(key):
            return "–" if r.get(key) is None else ("yes" if r[key] else "no")
        lines.append(
            f"{r['trial']:>5} {r['repeat']:>3} {num('actual_period_ms', '8.3f'):>8} {num('actual_duty', '6.3f'):>6} "
            f"{r['force_mN']:>8.2f} {num('velocity_mm_s', '9.3f'):>9} {num('velocity_uncertainty_mm_s', '8.3f'):>8} "
            f"{num('model_velocity_mm_s', '7.3f'):>7} {flag('model_impacting'):>6} {flag('impacting_measured'):>4}  {r['status']}"
        )
    return "\n".join(lines)


def _compile_in_background() -> threading.Thread:
    """numba's cache filled by worker processes (:func:`sim_bench.kernels.compile_all`) while
    the rig connects; should that fail, the engine compiles the kernels itself."""

    def compile_kernels() -> None:
        from sim_bench.kernels import CompileError, compile_all

        try:
            compile_all()
        except (CompileError, OSError) as error:
            logging.getLogger("capsule_rig.cli").warning("compiling the kernels in worker processes failed: %s", error)

    thread = threading.Thread(target=compile_kernels, name="kernel-compile", daemon=True)
    thread.start()
    return thread


def _await(compiling: threading.Thread, report) -> None:
    """Wait for the background compile, saying so when it is still under way."""
    if not compiling.is_alive():
        return
    print("preparing: compiling the numba kernels (the first time only) …", file=report, flush=True)
    started = time.monotonic()
    compiling.join()
    print(f"preparing: kernels compiled in {time.monotonic() - started:.0f} s", file=report, flush=True)


def _terminate(signum, frame) -> None:
    raise SystemExit(128 + signum)


def run_campaign(plan_path: str, rig_kind: str, config_path: str | None, data_dir: Path, check_only: bool = False,
                 as_json: bool = False) -> int:
    """Load, check, connect, run, report; returns the exit code. With ``check_only`` the
    plan is validated and checked against the rig's limits, and nothing is connected. With
    ``as_json`` progress goes to stderr and stdout gets one JSON document: the campaign's
    final state, its trial results, and an adaptive plan's ``optimum`` or ``boundary``."""
    from rig.assemble import coil_calibration
    from rig.config import ConfigError, load_rig_config
    from rig.data.records import outcome_lines
    from rig.engine.plan import PlanError, envelope, load_plan
    from rig.engine.safety import PlanRefused, check_plan

    try:
        plan = load_plan(plan_path)
        config = load_rig_config(config_path)
        if rig_kind == "bench":
            config.require_bench()
        trials = envelope(plan)
        check_plan(trials, coil_calibration(config), config.limits)
    except PlanRefused as refused:
        print(f"capsule-rig: error: {refused}", file=sys.stderr)
        print("nothing was started.", file=sys.stderr)
        return 2
    except (PlanError, ConfigError) as error:
        return _error(str(error))
    if check_only:
        return _checked(plan, trials, rig_kind, as_json)
    report = sys.stderr if as_json else sys.stdout
    from rig.campaign import open_session

    compiling = _compile_in_background()
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        try:
            session = open_session(rig_kind, config, data_dir)
        except Exception as error:
            return _error(f"cannot connect the {rig_kind} rig: {error}")
        with session:
            session.engine.prepare(plan)
            at_most = "up to " if plan.adaptive is not None else ""
            print(f"campaign {plan.name!r}: {at_most}{plan.trial_count} trial(s) on the {rig_kind} rig; data in {data_dir}",
                  file=report)
            printer = ProgressPrinter(plan.trial_count, report)
            unsubscribe = session.engine.events.subscribe(printer)
            started = time.monotonic()
            try:
                _await(compiling, report)
                status = session.engine.run(plan)
            except KeyboardInterrupt:
                session.engine.events.drain()
                print("\ninterrupted: PWM stopped, supply output off; campaign marked aborted.", file=sys.stderr)
                return 130
            except SystemExit as exit_:
                session.engine.events.drain()
                print("terminated: PWM stopped, supply output off; campaign marked aborted.", file=sys.stderr)
                return int(exit_.code or 143)
            session.engine.events.drain()
            unsubscribe()
            if as_json:
                print(json.dumps(status.to_json(), indent=2))
                return EXIT_STATES.get(status.state, 1)
            print()
            print(_result_table(status.results))
            print()
            print(f"campaign {status.campaign_id}: {status.state} ({status.message}) in {time.monotonic() - started:.0f} s")
            for line in outcome_lines(status.outcome):
                print(line)
            print(f"recording: {status.mcap_path}")
            if status.report_path:
                print(f"report:    {status.report_path}")
            print(f"index:     {session.store.index_path}")
            return EXIT_STATES.get(status.state, 1)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _checked(plan, trials, rig_kind: str, as_json: bool) -> int:
    """What ``run --check`` prints of a plan that passed: its trials (an adaptive plan's
    budget), excitation and rest [s]; nothing was started."""
    if plan.adaptive is not None:
        summary = {"plan": plan.name, "trials": plan.trial_count, "adaptive": plan.adaptive.objective,
                   "box": plan.adaptive.free, "within_limits": True}
        text = (f"plan {plan.name!r}: adaptive {plan.adaptive.objective}, up to {plan.trial_count} trial(s) over the box "
                + ", ".join(f"{name} [{low:g}, {high:g}]" for name, (low, high) in plan.adaptive.free.items()))
    else:
        excitation, rest = sum(t.duration for t in trials), sum(t.rest for t in trials[:-1])
        summary = {"plan": plan.name, "trials": len(trials), "excitation_s": excitation, "rest_s": rest, "within_limits": True}
        text = f"plan {plan.name!r}: {len(trials)} trial(s), {excitation:.1f} s of excitation, {rest:.1f} s of rest"
    print(json.dumps(summary, indent=2) if as_json else f"{text}; within the {rig_kind} rig's limits; nothing was started")
    return 0


def _run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    try:
        data = data_folder(args, "run")
    except DataFolderError as error:
        return _error(str(error))
    return run_campaign(args.plan, args.rig, args.config, data, args.check, args.json)


def _demo(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    plan = EXAMPLES / DEMO_PLAN
    if not plan.exists():
        return _error(f"the demo plan {plan} is missing (run from a source checkout installed with pip install -e .)")
    try:
        data = data_folder(args, "demo")
    except DataFolderError as error:
        return _error(str(error))
    print(f"demo: {plan.name} (the paper's Fig. 15a sweep) on the digital twin")
    return run_campaign(str(plan), "sim", None, data)


def _reading(handler):
    """A ``runs`` handler given the data folder's store, opened for reading: a missing
    folder is an error (exit 2), never created."""

    def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
        from rig.data.store import DATA_ENV, NoDataFolder, RunStore

        try:
            store = RunStore(data_folder(args, f"runs {args.runs_command}"), create=False)
        except DataFolderError as error:
            return _error(str(error))
        except NoDataFolder as error:
            return _error(f"{error}; name the data folder with --data or ${DATA_ENV}")
        return handler(args, store)

    return run


@_reading
def _runs_list(args: argparse.Namespace, store) -> int:
    rows = store.campaigns(args.limit)
    if args.json:
        print(json.dumps([{**row.to_json(), "trials_done": len(store.trials(row.id))} for row in rows], indent=2))
        return 0
    if not rows:
        print(f"no campaigns in {store.root}")
        return 0
    print(f"{'id':<48} {'state':<10} {'trials':>7}  name")
    for row in rows:
        done = len(store.trials(row.id))
        print(f"{row.id:<48} {row.state:<10} {done:>3}/{row.trials_planned:<3}  {row.name}")
    return 0


@_reading
def _runs_show(args: argparse.Namespace, store) -> int:
    from rig.data.records import outcome_lines
    from rig.data.store import UnknownCampaign

    try:
        row = store.campaign(args.id)
    except (ValueError, UnknownCampaign) as error:
        return _error(str(error))
    if args.json:
        print(json.dumps({**row.to_json(), "results": store.trials(row.id)}, indent=2))
        return 0
    print(f"campaign {row.id}: {row.name} on the {row.rig} rig")
    print(f"state:     {row.state}{' (' + row.message + ')' if row.message else ''}")
    print(f"recording: {row.mcap_path}")
    if row.report_path:
        print(f"report:    {row.report_path}")
    for line in outcome_lines(row.outcome):
        print(line)
    print()
    print(_result_table(store.trials(row.id)))
    return 0


@_reading
def _runs_export(args: argparse.Namespace, store) -> int:
    from rig.data.store import UnknownCampaign

    try:
        row = store.campaign(args.id)
        text = store.export_csv(args.id) if args.csv is not None or args.video is None else None
    except (ValueError, UnknownCampaign) as error:
        return _error(str(error))
    if text is not None and args.csv in (None, "-"):
        sys.stdout.write(text)
    elif text is not None:
        Path(args.csv).write_text(text, encoding="utf-8")
        print(f"wrote {args.csv}")
    if args.video is None:
        return 0
    return _export_videos(row, args, sys.stderr if text is not None and args.csv in (None, "-") else sys.stdout)


def _export_videos(row, args: argparse.Namespace, report) -> int:
    """``runs export --video DIR``: each trial's film as a video file, one line per file to ``report``."""
    from rig.data.video import export_videos

    if not Path(row.mcap_path).is_file():
        return _error(f"campaign {row.id} has no recording to take the films from")
    done = export_videos(row.mcap_path, args.video, row.id, args.codec, args.marker)
    for note in done.notes:
        print(f"capsule-rig: note: {note}", file=sys.stderr)
    if not done.videos:
        return _error(f"the recording of campaign {row.id} has no camera frames")
    for video in done.videos:
        print(f"wrote {video.path} (trial {video.trial}: {video.frames} frames at {video.fps:.2f} fps, "
              f"{video.codec.upper()}{', marker drawn' if video.marker else ''})", file=report)
    return 0


def _runs_layout(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from rig.data.foxglove import layout_text

    if args.file == "-":
        sys.stdout.write(layout_text())
        return 0
    Path(args.file).write_text(layout_text(), encoding="utf-8")
    print(f"wrote {args.file}: in Foxglove, Layouts → Import from file…, then open a campaign's .mcap")
    return 0


def _agreement_table(agreement) -> str:
    lines = [f"{'T [ms]':>8} {'D':>6} {'P_d':>6} {'deliv.':>6} {'n':>2} {'measured [mm/s]':>22} {'model [mm/s]':>12} "
             f"{'95 % band':>17} {'steady':>7} {'z':>7}"]
    for s in agreement.settings:
        delivered = f"{s.delivered_force_mN:6.2f}" if s.delivered_force_mN is not None else "     –"
        steady = f"{s.model_steady_state_mm_s:7.3f}" if s.model_steady_state_mm_s is not None else "      –"
        z = f"{s.z:7.2f}" if s.z is not None else "      –"
        measured = f"{s.measured_mean_mm_s:.3f} ± {s.measured_sem_mm_s:.3f} ({s.measured_uncertainty_from[0]})"
        band = f"[{s.model_band95_mm_s[0]:.3f}, {s.model_band95_mm_s[1]:.3f}]"
        lines.append(f"{s.period_ms:8.3f} {s.duty:6.3f} {s.force_mN:6.2f} {delivered} {s.n:>2} {measured:>22} {s.model_mm_s:12.3f} "
                     f"{band:>17} {steady} {z}")
    chi2 = "–" if agreement.chi2_per_dof is None else f"{agreement.chi2_per_dof:.3g}"
    lines.append("")
    lines.append(f"chi2/dof = {chi2} over {agreement.dof} setting(s); {'AGREES' if agreement.agree else 'DISAGREES'} "
                 f"with the model ({agreement.criterion})")
    lines.append(f"model band: {agreement.band}; measured ± standard uncertainty of the mean (r: repeats, t: tracker)")
    return "\n".join(lines)


@_reading
def _runs_compare(args: argparse.Namespace, store) -> int:
    from calibration import CalibrationError
    from rig.data.campaign_comparison import compare_campaign
    from rig.data.store import UnknownCampaign

    try:
        agreement = compare_campaign(store, args.id, args.calibration)
    except (ValueError, UnknownCampaign, CalibrationError) as error:
        return _error(str(error))
    except OSError as error:
        return _error(f"--calibration {args.calibration}: {error.strerror or error}")
    if args.json:
        print(json.dumps(agreement.to_json(), indent=2))
    else:
        print(_agreement_table(agreement))
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    run = commands.add_parser("run", help=COMMANDS["run"],
                              description="Run a campaign plan (TOML or JSON) with a live progress line per trial.")
    run.add_argument("plan", help="plan file (.toml or .json)")
    run.add_argument("--rig", choices=("sim", "bench"), required=True, help="the digital twin or the bench")
    run.add_argument("--config", help="rig configuration file (TOML); required for --rig bench")
    add_data_option(run)
    run.add_argument("--check", action="store_true",
                     help="validate the plan and check it against the rig's limits, then stop: nothing is connected or started")
    run.add_argument("--json", action="store_true",
                     help="print the final document as JSON (progress goes to stderr): state, results, optimum or boundary")
    run.set_defaults(handler=_run)

    demo = commands.add_parser("demo", help=COMMANDS["demo"],
                               description="Run examples/fig15a.toml on the twin and print where the report is.")
    add_data_option(demo)
    demo.set_defaults(handler=_demo)

    runs = commands.add_parser("runs", help=COMMANDS["runs"],
                               description="Browse the run index of a data folder.")
    runs_commands = runs.add_subparsers(dest="runs_command", required=True, metavar="COMMAND")
    listing = runs_commands.add_parser("list", help="campaigns, newest first")
    listing.add_argument("--limit", type=int, default=50)
    show = runs_commands.add_parser("show", help="one campaign and its trials")
    show.add_argument("id")
    for sub in (listing, show):
        sub.add_argument("--json", action="store_true", help="print JSON: the index rows (show: with the trial results)")
    export = runs_commands.add_parser("export", help="a campaign's trials as CSV, its films as video files")
    export.add_argument("id")
    export.add_argument("--csv", nargs="?", const="-", default=None, metavar="FILE",
                        help="write the CSV to FILE (default stdout; with --video only when given)")
    export.add_argument("--video", metavar="DIR", help="write each trial's film to DIR as a video file at the recorded frame rate")
    export.add_argument("--codec", choices=("mjpg", "ffv1"), default="mjpg",
                        help="MJPG in .avi (default) or lossless FFV1 in .mkv (MJPG when OpenCV cannot write FFV1)")
    export.add_argument("--marker", action="store_true", help="draw the tracked capsule on each frame")
    compare = runs_commands.add_parser(
        "compare", help="a campaign against the model, with uncertainties and a verdict",
        description="Each setting's measured V_avg (mean, standard error, 95 %% interval) against the model predicted "
                    "the way the trials were measured, with the model's Monte Carlo band over the calibration, z, "
                    "chi2/dof and whether they agree.")
    compare.add_argument("id")
    compare.add_argument("--calibration", help="compare with this calibration file instead of the one recorded with the campaign")
    compare.add_argument("--json", action="store_true", help="print one JSON object")
    for sub, handler in ((listing, _runs_list), (show, _runs_show), (export, _runs_export), (compare, _runs_compare)):
        add_data_option(sub)
        sub.set_defaults(handler=handler)
    layout = runs_commands.add_parser(
        "layout", help="the Foxglove layout for campaign recordings",
        description="Write the Foxglove layout (camera with the tracked capsule, x and supply plots, log); in Foxglove: "
                    "Layouts → Import from file…, then open a campaign's .mcap.")
    layout.add_argument("file", nargs="?", default="-", metavar="FILE", help="write to FILE (default stdout)")
    layout.set_defaults(handler=_runs_layout)

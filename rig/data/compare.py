"""Experiment against model: the campaign's agreement with the model, figures, CSV and an HTML report.

The comparison is :func:`rig.data.campaign_comparison.compare_campaign` (the one the REST API and
``capsule-rig runs compare`` give): per setting the measured mean with its t interval (the
tracker's ±1.96σ with one repeat), the model predicted as measured (delivered RL excitation,
from rest, the trial's window) with its Monte Carlo band, z, and χ²/dof with a verdict. The
report puts the verdict in its headline and shows V_avg against the swept parameter with the
model's steady states along the sweep at the delivered excitation (stable branch solid,
unstable dashed; :mod:`rig.data.sweep_model`), z per setting, measured against modelled
displacement time histories (Fig. 15b–d) and the setting of fastest progression; a campaign
over both T and D also gets the (T, D) plane with the model's impacting region and grazing
boundary (Fig. 16). A campaign run with an identified calibration also gets the calibrated
and the identified model side by side (:mod:`rig.data.identified_report`).
"""

from __future__ import annotations

import csv
import html
import json
import math
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rig.data.agreement import DRAWS, Z_LIMIT, Agreement, SettingAgreement, comparable  # noqa: E402
from rig.data.identified_report import identified_section  # noqa: E402
from rig.ports.analysis import Predictor  # noqa: E402
from rig.data.campaign_comparison import compare_campaign, recorded_calibration  # noqa: E402
from rig.engine.plan import Adaptive, Plan  # noqa: E402
from rig.data.recording import read_recording  # noqa: E402
from rig.data.records import outcome_lines  # noqa: E402
from rig.data.search_figure import search_figure  # noqa: E402
from rig.data.store import RESULT_COLUMNS, RunStore  # noqa: E402
from rig.data.sweep_model import SweepModel, sweep_model  # noqa: E402

AXES = {"period_ms": "period T [ms]", "duty": "duty cycle D [-]", "force_mN": "force P_d [mN]"}
TRIAL_AXES = {"period_ms": "actual_period_ms", "duty": "actual_duty", "force_mN": "force_mN"}
"""swept axis -> the trial field it is read from"""
PLANE_POINTS = 41
HISTORY_TRIALS = 3
HISTORY_SAMPLE_RATE = 1000.0
"""[Hz] samples of the model displacement drawn beside a measured history (at most HISTORY_POINTS)"""
HISTORY_POINTS = 4000
"""At most this many points of each line of a history figure (a controlled run lasts minutes)"""
HISTORY_TOPICS = ("/tracking/capsule", "/twin/truth")
"""What the history figure reads of the recording (the picked trials only)"""
SETTING_COLUMNS = ("setting", "period_ms", "duty", "force_mN", "delivered_force_mN", "n", "measured_mean_mm_s",
                   "measured_sd_mm_s", "measured_sem_mm_s", "measured_ci95_mm_s", "measured_uncertainty_from",
                   "model_mm_s", "model_band68_mm_s", "model_band95_mm_s", "model_steady_state_mm_s", "z")


def swept_axis(settings: list[SettingAgreement]) -> tuple[str | None, list[SettingAgreement]]:
    """The parameter the campaign sweeps and the settings on that sweep (the others held
    at their most common values); None when every setting is the same."""
    best, best_group = None, []
    for axis in AXES:
        others = [a for a in AXES if a != axis]
        keys = Counter(tuple(round(getattr(s, a), 4) for a in others) for s in settings)
        if not keys:
            continue
        key, _ = keys.most_common(1)[0]
        group = [s for s in settings if tuple(round(getattr(s, a), 4) for a in others) == key]
        distinct = len({round(getattr(s, axis), 4) for s in group})
        if distinct > 1 and len(group) > len(best_group):
            best, best_group = axis, group
    return best, sorted(best_group, key=lambda s: getattr(s, best)) if best else []


def delivered_excitation(trials: list[dict]) -> tuple[float, float]:
    """Mean delivered force [mN] (the requested one where none was recorded) and mean coil
    time constant [ms] (0 where none was recorded) over ``trials``."""
    forces = [t["delivered_force_mN"] if t.get("delivered_force_mN") is not None else t["force_mN"] for t in trials]
    taus = [t.get("coil_time_constant_ms") or 0.0 for t in trials]
    return float(np.mean(forces)), float(np.mean(taus))


def _on_sweep(trials: list[dict], sweep: list[SettingAgreement]) -> list[dict]:
    settings = {s.setting for s in sweep}
    return [t for t in comparable(trials) if t["setting"] in settings]


BRANCH_SETTINGS = 3
"""Settings a sweep needs before the report continues its periodic orbits (fewer: the steady state from rest alone)"""


def model_along_sweep(predictor: Predictor, mcap_path: str, axis: str, sweep: list[SettingAgreement], trials: list[dict]) -> SweepModel:
    """The model's steady states over the sweep's range at the delivered excitation of its trials."""
    values = [getattr(s, axis) for s in sweep]
    fixed = {a: getattr(sweep[0], a) for a in AXES if a != axis}
    force, tau = delivered_excitation(_on_sweep(trials, sweep))
    budget = None if len(sweep) >= BRANCH_SETTINGS else 0.0
    return sweep_model(predictor, recorded_calibration(mcap_path).params, axis, (min(values), max(values)), fixed, force, tau,
                       budget)


def fastest(axis: str, sweep: list[SettingAgreement], model: SweepModel) -> tuple[float, float | None]:
    """The values of ``axis`` (its unit) with the greatest measured mean and the greatest
    from-rest steady state."""
    measured = getattr(max(sweep, key=lambda s: s.measured_mean_mm_s), axis)
    known = [(v, g) for v, g in zip(model.velocity_mm_s, model.grid) if v is not None]
    return float(measured), (float(max(known)[1]) if known else None)


def rms_difference(agreement: Agreement) -> float | None:
    """RMS over the settings of measured mean − model as measured [mm/s]."""
    diffs = [s.measured_mean_mm_s - s.model_mm_s for s in agreement.settings]
    return float(math.sqrt(np.mean(np.square(diffs)))) if diffs else None


def _with_next(mask: np.ndarray) -> np.ndarray:
    """``mask`` widened by one point after each run, so that adjacent runs of a line meet."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    return out


def _draw_model_curves(ax, model: SweepModel) -> None:
    grid = np.array(model.grid)
    rest = np.array([np.nan if v is None else v for v in model.velocity_mm_s])
    ax.plot(grid, rest, "-", color="0.55", lw=0.9, label="model steady state from rest")
    labelled = {True: False, False: False}
    for branch in model.branches:
        x = np.array([p.value for p in branch])
        v = np.array([p.velocity_mm_s for p in branch])
        stable = np.array([p.stable for p in branch])
        for flag, style in ((True, "-"), (False, "--")):
            shown = np.where(_with_next(stable == flag), v, np.nan)
            label = None if labelled[flag] else f"model periodic orbits, {'stable' if flag else 'unstable'} (continuation)"
            ax.plot(x, shown, style, color="tab:blue", lw=1.5 if flag else 1.1, label=label)
            labelled[flag] = True
    if model.note:
        ax.text(0.01, 0.01, model.note, transform=ax.transAxes, fontsize=7, color="tab:red", va="bottom")


def _draw_model_band(ax, axis: str, sweep: list[SettingAgreement]) -> None:
    """Per setting the model's 95 % and 68 % band (shaded, a narrow column each) and its value as measured."""
    x = np.array([getattr(s, axis) for s in sweep])
    half = 0.012 * (x.max() - x.min())
    for key, alpha, label in (("model_band95_mm_s", 0.25, "model band 95 %"), ("model_band68_mm_s", 0.45, "model band 68 %")):
        for i, (value, s) in enumerate(zip(x, sweep)):
            lo, hi = getattr(s, key)
            ax.fill_between([value - half, value + half], lo, hi, color="tab:orange", alpha=alpha, lw=0,
                            label=label if i == 0 else None)
    ax.plot(x, [s.model_mm_s for s in sweep], "D", color="tab:orange", mec="k", mew=0.5, ms=5,
            label="model as measured (delivered excitation, from rest, trial window)")


def _draw_measured(ax, axis: str, sweep: list[SettingAgreement], trials: list[dict]) -> None:
    repeats = _on_sweep(trials, sweep)
    ax.plot([t[TRIAL_AXES[axis]] for t in repeats], [t["velocity_mm_s"] for t in repeats], "o", color="tab:red",
            alpha=0.25, ms=4, mew=0, label="measured, each repeat")
    for source, marker, label in (("repeats", "s", "measured mean, 95 % t interval"),
                                  ("tracker", "^", "measured (n = 1), tracker ±1.96σ")):
        chosen = [s for s in sweep if s.measured_uncertainty_from == source]
        if not chosen:
            continue
        mean = np.array([s.measured_mean_mm_s for s in chosen])
        yerr = np.array([[m - s.measured_ci95_mm_s[0] for m, s in zip(mean, chosen)],
                         [s.measured_ci95_mm_s[1] - m for m, s in zip(mean, chosen)]])
        ax.errorbar([getattr(s, axis) for s in chosen], mean, yerr=yerr, fmt=marker, color="tab:red", mfc="none",
                    ms=7, capsize=3, label=label)


def _velocity_figure(path: Path, axis: str, sweep: list[SettingAgreement], trials: list[dict], model: SweepModel) -> None:
    fig, ax = plt.subplots(figsize=(8.0, 5.0), dpi=110)
    _draw_model_curves(ax, model)
    _draw_model_band(ax, axis, sweep)
    _draw_measured(ax, axis, sweep, trials)
    ax.axhline(0, color="0.8", lw=0.8)
    ax.set_xlabel(AXES[axis])
    ax.set_ylabel("average velocity [mm/s]")
    fixed = ", ".join(f"{k} = {v:.4g}" for k, v in model.fixed.items() if k != "force_mN")
    ax.set_title(f"V_avg against {AXES[axis].split(' [')[0]} ({fixed}; delivered P_d = {model.force_mN:.3g} mN, "
                 f"τ = {model.time_constant_ms:.3g} ms)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _residual_figure(path: Path, axis: str | None, agreement: Agreement) -> None:
    """z per setting against the swept parameter (the setting number without one), with ±Z_LIMIT."""
    settings = [s for s in agreement.settings if s.z is not None]
    x = [getattr(s, axis) if axis else s.setting for s in settings]
    fig, ax = plt.subplots(figsize=(8.0, 3.0), dpi=110)
    ax.axhspan(-Z_LIMIT, Z_LIMIT, color="tab:green", alpha=0.08)
    for level in (-Z_LIMIT, Z_LIMIT):
        ax.axhline(level, color="tab:green", ls="--", lw=1)
    ax.axhline(0, color="0.6", lw=0.8)
    ax.plot(x, [s.z for s in settings], "o", color="tab:red")
    ax.set_xlabel(AXES[axis] if axis else "setting")
    ax.set_ylabel("z = (measured − model) / σ")
    ax.set_title(f"residuals per setting (±{Z_LIMIT:g} dashed)", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def model_impacting(trials: list[dict]) -> dict[int, bool]:
    """Per setting, whether most of its trials' steady-state models touch an end stop."""
    votes: dict[int, list[bool]] = {}
    for trial in comparable(trials):
        if trial.get("model_impacting") is not None:
            votes.setdefault(int(trial["setting"]), []).append(bool(trial["model_impacting"]))
    return {setting: Counter(v).most_common(1)[0][0] for setting, v in votes.items()}


def _plane_figure(path: Path, settings: list[SettingAgreement], trials: list[dict], predictor: Predictor) -> None:
    """Fig. 16 style: the (T, D) plane at the campaign's force, the model's impacting region
    and grazing boundary on a fine grid at the delivered excitation, each setting coloured by
    its measured mean."""
    force = Counter(round(s.force_mN, 4) for s in settings).most_common(1)[0][0]
    points = [s for s in settings if round(s.force_mN, 4) == force]
    delivered, tau = delivered_excitation(_on_sweep(trials, points))
    periods = np.array([s.period_ms for s in points])
    duties = np.array([s.duty for s in points])
    pad_t, pad_d = 0.06 * np.ptp(periods), 0.06 * np.ptp(duties)
    grid_t = np.linspace(max(periods.min() - pad_t, 1.0), periods.max() + pad_t, PLANE_POINTS)
    grid_d = np.linspace(max(duties.min() - pad_d, 0.01), min(duties.max() + pad_d, 0.99), PLANE_POINTS)
    impacting = np.array([[predictor.predict(t * 1e-3, d, delivered * 1e-3, tau * 1e-3).impacting for t in grid_t]
                          for d in grid_d], dtype=float)
    fig, ax = plt.subplots(figsize=(7.5, 5.0), dpi=110)
    ax.contourf(grid_t, grid_d, impacting, levels=[-0.5, 0.5, 1.5], colors=["#f4f4f4", "#dde8f6"])
    if 0 < impacting.mean() < 1:
        ax.contour(grid_t, grid_d, impacting, levels=[0.5], colors="tab:blue", linewidths=1.5)
    v = np.array([s.measured_mean_mm_s for s in points])
    flags = model_impacting(trials)
    for marker, flag, label in (("^", True, "model: impacting"), ("s", False, "model: non-impacting")):
        chosen = np.array([flags.get(s.setting, False) == flag for s in points])
        if chosen.any():
            shown = ax.scatter(periods[chosen], duties[chosen], c=v[chosen], marker=marker, s=70, cmap="viridis",
                               vmin=v.min(), vmax=v.max(), edgecolors="k", label=label)
    fig.colorbar(shown, ax=ax, label="measured V_avg [mm/s]")
    ax.set_xlabel(AXES["period_ms"])
    ax.set_ylabel(AXES["duty"])
    ax.set_title(f"impacting region of the model (shaded) and its grazing boundary, P_d = {force:g} mN requested, "
                 f"{delivered:.3g} mN delivered, τ = {tau:.3g} ms", fontsize=9)
    ax.legend(fontsize=8, loc="best", framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _spans_plane(settings: list[SettingAgreement]) -> bool:
    return len({round(s.period_ms, 4) for s in settings}) > 1 and len({round(s.duty, 4) for s in settings}) > 1


def _draw_history(ax, trial: dict, tracks: list[dict], truths: list[dict], predictor: Predictor) -> None:
    rows = [m for m in tracks if m["trial"] == trial["trial"] and not m["lost"] and m["x_mm"] is not None]
    t = np.array([m["t_s"] for m in rows])
    x = np.array([m["x_mm"] for m in rows])
    if t.size:
        ax.plot(t, x - np.interp(0.0, t, x), "-", color="tab:red", lw=1.2, label="measured (tracked)")
    truth = [m for m in truths if m["trial"] == trial["trial"]]
    if truth:
        tt = np.array([m["t_s"] for m in truth])
        xt = np.array([m["x_mm"] for m in truth])
        ax.plot(tt, xt - np.interp(0.0, tt, xt), ":", color="0.3", lw=1, label="twin ground truth")
    window = (trial["window_start_s"], trial["window_end_s"])
    force, tau = delivered_excitation([trial])
    end = _history_end(trial)
    tm, xm = predictor.displacement(trial["actual_period_ms"] * 1e-3, trial["actual_duty"], force * 1e-3,
                                    end, min(HISTORY_SAMPLE_RATE, HISTORY_POINTS / end), tau * 1e-3)
    ax.plot(tm, xm * 1e3, "-", color="tab:blue", lw=1.2, label="model from rest, delivered excitation")
    ax.axvspan(*window, color="tab:green", alpha=0.07, label="v_avg window")
    ax.set_title(f"trial {trial['trial']}: T = {trial['actual_period_ms']:.2f} ms, D = {trial['actual_duty']:.3f}, "
                 f"P_d = {trial['force_mN']:.2f} mN requested, {force:.2f} mN delivered, τ = {tau:.2f} ms; "
                 f"v = {trial['velocity_mm_s']:.2f} mm/s, model {_fmt(trial['model_velocity_mm_s'], 2)} mm/s", fontsize=8)
    ax.set_ylabel("X_c [mm]")
    ax.grid(alpha=0.3)


def _history_figure(path: Path, recording, picks: list[dict], predictor: Predictor) -> None:
    fig, axes = plt.subplots(len(picks), 1, figsize=(7.5, 2.6 * len(picks)), dpi=110, squeeze=False)
    tracks = recording.on("/tracking/capsule")
    truths = recording.on("/twin/truth")
    for ax, trial in zip(axes[:, 0], picks):
        _draw_history(ax, trial, tracks, truths, predictor)
    axes[-1, 0].set_xlabel("time since the first pulse [s]")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def with_difference(trial: dict) -> dict:
    """The trial with ``difference_mm_s`` = measured − model v_avg (None when either is missing)."""
    measured, model = trial.get("velocity_mm_s"), trial.get("model_velocity_mm_s")
    return {**trial, "difference_mm_s": None if measured is None or model is None else measured - model}


def _history_end(trial: dict) -> float:
    """How far a trial's history is drawn [s since the first pulse]: to its window's end."""
    return max(trial["window_end_s"], 0.1)


def _history_picks(trials: list[dict]) -> list[dict]:
    """Up to three trials whose time histories are drawn: the fastest, the median and the slowest."""
    ok = sorted(comparable(trials), key=lambda t: t["velocity_mm_s"])
    if len(ok) <= HISTORY_TRIALS:
        return ok
    return [ok[-1], ok[len(ok) // 2], ok[0]]


def setting_rows(agreement: Agreement) -> list[dict]:
    """The Agreement's settings as flat rows: each interval as ``..._lo`` and ``..._hi``."""
    rows = []
    for setting in agreement.to_json()["settings"]:
        row = {}
        for key, value in setting.items():
            if isinstance(value, list):
                row[f"{key}_lo"], row[f"{key}_hi"] = value
            else:
                row[key] = value
        rows.append(row)
    return rows


def _write_csv(path: Path, rows: list[dict], columns) -> None:
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(columns), lineterminator="\n", extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v, digits) for v in value) + "]"
    return html.escape(str(value))


def verdict(agreement: Agreement) -> str:
    """One line: agrees or disagrees, χ²/dof over dof settings, and the criterion."""
    if not agreement.dof:
        return "no setting could be compared with the model (no trial ran to the end with a velocity)"
    word = "agrees" if agreement.agree else "disagrees"
    return (f"The campaign {word} with the model: χ²/dof = {agreement.chi2_per_dof:.3g} over {agreement.dof} setting(s), "
            f"P = {agreement.p_value:.3g} (criterion: {agreement.criterion})")


def _table(rows: list[dict], cols) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(r.get(c))}</td>" for c in cols) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


TRIAL_COLUMNS = ("trial", "setting", "repeat", "actual_period_ms", "actual_duty", "force_mN", "delivered_force_mN",
                 "coil_time_constant_ms", "voltage_V", "velocity_mm_s", "velocity_uncertainty_mm_s", "model_velocity_mm_s",
                 "model_steady_state_mm_s", "difference_mm_s", "model_impacting", "frames", "frames_lost", "status", "message")


def _html(summary: dict, agreement: Agreement, trials: list[dict], figures: list[str], name: str, identified: str = "") -> str:
    axis = summary["axis"]
    unit = {"period_ms": "ms", "duty": "", "force_mN": "mN"}.get(axis or "", "")
    facts = [
        ("trials ok", f"{summary['trials_ok']} of {summary['trials_total']}"),
        ("swept parameter", AXES.get(axis, "none")),
        ("model band", html.escape(agreement.band)),
        ("RMS difference measured − model as measured", f"{_fmt(summary['rms_difference_mm_s'])} mm/s"),
        ("fastest progression, measured", f"{_fmt(summary['fastest_measured'], 4)} {unit}"),
        ("fastest progression, model steady state", f"{_fmt(summary['fastest_model'], 4)} {unit}"),
    ]
    if summary["model_curve"] and summary["model_curve"]["note"]:
        facts.append(("model curve", html.escape(summary["model_curve"]["note"])))
    for line in outcome_lines(summary["outcome"]):
        name, _, text = line.partition(":")
        facts.append((f"search {name}", html.escape(text.strip())))
    state = "agree" if agreement.agree else "disagree"
    images = "".join(f'<figure><img src="{html.escape(f)}" alt="{html.escape(f)}"></figure>' for f in figures)
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(name)} — campaign report</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em; color: #222; }}
table {{ border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }}
th, td {{ border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }}
th {{ background: #f3f3f3; }}
img {{ max-width: 100%; }}
dt {{ font-weight: 600; }}
.verdict {{ font-size: 1.15em; padding: 0.5em 0.8em; border-left: 6px solid; }}
.verdict.agree {{ border-color: #2a8a3a; background: #eef8f0; }}
.verdict.disagree {{ border-color: #b3261e; background: #fcefee; }}
</style></head><body>
<h1>{html.escape(name)}</h1>
<p class="verdict {state}">{html.escape(verdict(agreement))}</p>
<p>Campaign <code>{html.escape(summary['campaign_id'])}</code>: measured average velocity (eq. 14, over each trial's window
after the settle time) against the capsule model predicted the way it was measured: the excitation the coil delivered
(RL current rise), from rest, over the same window; beside it the model's steady state.</p>
<dl>{''.join(f'<dt>{html.escape(k)}</dt><dd>{v}</dd>' for k, v in facts)}</dl>
{images}
{identified}<h2>Settings (measured mean with standard error and 95 % interval; model as measured with its band; z)</h2>
{_table([asdict(s) for s in agreement.settings], SETTING_COLUMNS)}
<h2>Trials</h2>
{_table(trials, TRIAL_COLUMNS)}
<p>Files: <a href="results.csv">results.csv</a> (per trial), <a href="settings.csv">settings.csv</a> (per setting),
<a href="summary.json">summary.json</a>.</p>
</body></html>
"""


def _adaptive(row) -> Adaptive | None:
    """The adaptive section of the campaign's plan, None for a grid (or a plan that no longer validates)."""
    try:
        return Plan.model_validate(row.plan).adaptive
    except ValueError:
        return None


def _figures(folder: Path, row, agreement: Agreement, trials: list[dict], predictor: Predictor) -> tuple[list[str], dict]:
    """Draw the report's figures; returns their file names and the facts of the sweep."""
    figures = []
    axis, sweep = swept_axis(agreement.settings)
    facts = {"axis": axis, "fastest_measured": None, "fastest_model": None, "model_curve": None}
    if axis:
        model = model_along_sweep(predictor, row.mcap_path, axis, sweep, trials)
        facts.update(zip(("fastest_measured", "fastest_model"), fastest(axis, sweep, model)), model_curve=asdict(model))
        _velocity_figure(folder / "velocity.png", axis, sweep, trials, model)
        figures.append("velocity.png")
    if agreement.dof:
        _residual_figure(folder / "residuals.png", axis, agreement)
        figures.append("residuals.png")
    if _spans_plane(agreement.settings):
        _plane_figure(folder / "plane.png", agreement.settings, trials, predictor)
        figures.append("plane.png")
    adaptive = _adaptive(row)
    if adaptive is not None:
        force, tau = delivered_excitation(trials) if trials else (row.plan["defaults"].get("force_mN", 0.0), 0.0)
        fixed = {**{k: row.plan["defaults"].get(k) for k in ("period_ms", "duty")}, "force_mN": force}
        search_figure(folder / "search.png", adaptive, fixed, tau, trials, row.outcome, predictor)
        figures.insert(0, "search.png")
    picks = _history_picks(trials)
    if picks and Path(row.mcap_path).exists():
        span_s = max(_history_end(t) for t in picks)
        recording = read_recording(row.mcap_path, HISTORY_TOPICS, trials=[t["trial"] for t in picks],
                                   thin_s=span_s / HISTORY_POINTS)
        _history_figure(folder / "histories.png", recording, picks, predictor)
        figures.append("histories.png")
    return figures, facts


def build_report(store: RunStore, campaign_id: str, predictor: Predictor, draws: int = DRAWS) -> Path:
    """Write ``DATA/<id>/report/`` (index.html, PNG figures, CSV, summary.json); returns index.html.
    ``draws``: Monte Carlo draws of the model band per setting."""
    row = store.campaign(campaign_id)
    folder = store.campaign_dir(campaign_id) / "report"
    folder.mkdir(parents=True, exist_ok=True)
    trials = [with_difference(t) for t in store.trials(campaign_id)]
    agreement = compare_campaign(store, campaign_id, draws=draws)
    figures, facts = _figures(folder, row, agreement, trials, predictor)
    identified = identified_section(store, row.mcap_path, trials, _history_picks(trials), folder) \
        if Path(row.mcap_path).exists() else None
    summary = {"campaign_id": campaign_id, **facts, "rms_difference_mm_s": rms_difference(agreement),
               "identified": None if identified is None else identified[1],
               "trials_ok": sum(1 for t in trials if t["status"] == "ok"), "trials_total": len(trials),
               "outcome": row.outcome, "agreement": agreement.to_json()}
    _write_csv(folder / "results.csv", trials, (*RESULT_COLUMNS, "difference_mm_s"))
    rows = setting_rows(agreement)
    _write_csv(folder / "settings.csv", rows, rows[0] if rows else SETTING_COLUMNS)
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    (folder / "index.html").write_text(_html(summary, agreement, trials, figures, row.name,
                                             identified[0] if identified else ""), encoding="utf-8")
    return folder / "index.html"

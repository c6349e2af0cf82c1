"""Experiment against model: per-setting statistics, figures, CSV and an HTML report.

Per trial the engine records v_avg measured (eq. 14) and the model's V_avg, A_f and
impacting at the period, duty and force actually run. Here the repeats of each setting
are pooled (mean ± sample standard deviation; one repeat keeps the tracker's own
uncertainty), the swept parameter is found, and the report shows V_avg against it with
the model curve (paper Figs. 15a / 17), measured against modelled displacement time
histories (Fig. 15b–d), the RMS difference and the setting of fastest progression
measured and modelled; a campaign over both T and D also gets the (T, D) plane with the
model's impacting region and grazing boundary (Fig. 16).
"""

from __future__ import annotations

import csv
import html
import json
import math
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rig.analysis import Predictor  # noqa: E402
from rig.recording import read_recording  # noqa: E402
from rig.store import RESULT_COLUMNS, RunStore  # noqa: E402

AXES = {"period_ms": "period T [ms]", "duty": "duty cycle D [-]", "force_mN": "force P_d [mN]"}
CURVE_POINTS = 121
PLANE_POINTS = 41
HISTORY_TRIALS = 3
HISTORY_SAMPLE_RATE = 1000.0
"""[Hz] samples of the model displacement drawn beside a measured history"""


@dataclass(frozen=True)
class SettingSummary:
    """The repeats of one setting pooled (edge units)."""

    setting: int
    period_ms: float
    duty: float
    force_mN: float
    repeats: int
    velocity_mm_s: float | None
    velocity_sd_mm_s: float | None
    model_velocity_mm_s: float | None
    model_max_force_mN: float | None
    model_impacting: bool | None
    difference_mm_s: float | None


@dataclass(frozen=True)
class CampaignComparison:
    """The comparison of one campaign (edge units). ``fastest_measured`` and ``fastest_model``
    are the values of the swept parameter ``axis`` (in its unit: ms, - or mN) at which
    the measured and the modelled V_avg are greatest."""

    campaign_id: str
    axis: str | None
    settings: list[SettingSummary]
    rms_difference_mm_s: float | None
    fastest_measured: float | None
    fastest_model: float | None
    trials_ok: int
    trials_total: int


def _measured(trials: list[dict]) -> list[dict]:
    """The trials that ran to the end and gave a velocity."""
    return [t for t in trials if t["status"] == "ok" and t["velocity_mm_s"] is not None]


def summarise(trials: list[dict]) -> list[SettingSummary]:
    """Pool the successful trials of every setting."""
    groups: dict[int, list[dict]] = defaultdict(list)
    for trial in _measured(trials):
        groups[trial["setting"]].append(trial)
    out = []
    for setting, rows in sorted(groups.items()):
        v = np.array([r["velocity_mm_s"] for r in rows])
        if len(rows) > 1:
            sd = float(np.std(v, ddof=1))
        else:
            sd = rows[0]["velocity_uncertainty_mm_s"]
        model = [r["model_velocity_mm_s"] for r in rows if r["model_velocity_mm_s"] is not None]
        model_v = float(np.mean(model)) if model else None
        force = [r["model_max_force_mN"] for r in rows if r["model_max_force_mN"] is not None]
        impacting = [r["model_impacting"] for r in rows if r["model_impacting"] is not None]
        mean = float(v.mean())
        out.append(SettingSummary(
            setting=setting,
            period_ms=float(np.mean([r["actual_period_ms"] or r["period_ms"] for r in rows])),
            duty=float(np.mean([r["actual_duty"] or r["duty"] for r in rows])),
            force_mN=float(rows[0]["force_mN"]),
            repeats=len(rows),
            velocity_mm_s=mean,
            velocity_sd_mm_s=sd,
            model_velocity_mm_s=model_v,
            model_max_force_mN=float(np.mean(force)) if force else None,
            model_impacting=bool(Counter(impacting).most_common(1)[0][0]) if impacting else None,
            difference_mm_s=None if model_v is None else mean - model_v,
        ))
    return out


def swept_axis(settings: list[SettingSummary]) -> tuple[str | None, list[SettingSummary]]:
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


def compare(store: RunStore, campaign_id: str, predictor: Predictor) -> tuple[CampaignComparison, list[SettingSummary], dict]:
    """The comparison, the sweep's settings and the dense model curve along the sweep."""
    trials = store.trials(campaign_id)
    settings = summarise(trials)
    axis, sweep = swept_axis(settings)
    curve: dict = {}
    fastest_measured = fastest_model = None
    if axis:
        values = np.array([getattr(s, axis) for s in sweep])
        grid = np.linspace(values.min(), values.max(), CURVE_POINTS)
        fixed = {a: getattr(sweep[0], a) for a in AXES if a != axis}
        model_v = []
        for value in grid:
            point = {**fixed, axis: value}
            model_v.append(predictor.predict(point["period_ms"] * 1e-3, point["duty"], point["force_mN"] * 1e-3).velocity * 1e3)
        curve = {"axis": axis, "grid": grid.tolist(), "velocity_mm_s": model_v, "fixed": fixed}
        fastest_measured = float(values[int(np.argmax([s.velocity_mm_s for s in sweep]))])
        fastest_model = float(grid[int(np.argmax(model_v))])
    diffs = [s.difference_mm_s for s in settings if s.difference_mm_s is not None]
    rms = float(math.sqrt(np.mean(np.square(diffs)))) if diffs else None
    comparison = CampaignComparison(
        campaign_id=campaign_id, axis=axis, settings=settings, rms_difference_mm_s=rms,
        fastest_measured=fastest_measured, fastest_model=fastest_model,
        trials_ok=sum(1 for t in trials if t["status"] == "ok"), trials_total=len(trials),
    )
    return comparison, sweep, curve


def _velocity_figure(path: Path, comparison: CampaignComparison, sweep: list[SettingSummary], trials: list[dict], curve: dict) -> None:
    axis = comparison.axis
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=110)
    if curve:
        ax.plot(curve["grid"], curve["velocity_mm_s"], "-", color="tab:blue", lw=1.5, label="model V_avg (steady state)")
    on_sweep = {s.setting for s in sweep}
    repeats = [t for t in _measured(trials) if t["setting"] in on_sweep]
    xs = [t["actual_period_ms"] if axis == "period_ms" else t["actual_duty"] if axis == "duty" else t["force_mN"]
          for t in repeats]
    ys = [t["velocity_mm_s"] for t in repeats]
    ax.plot(xs, ys, "o", color="0.6", ms=4, label="measured, each repeat")
    ax.errorbar([getattr(s, axis) for s in sweep], [s.velocity_mm_s for s in sweep], yerr=[s.velocity_sd_mm_s or 0 for s in sweep],
                fmt="s", color="tab:red", mfc="none", ms=7, capsize=3, label="measured mean ± s.d.")
    ax.axhline(0, color="0.8", lw=0.8)
    ax.set_xlabel(AXES[axis])
    ax.set_ylabel("average velocity [mm/s]")
    fixed = ", ".join(f"{k} = {v:.4g}" for k, v in curve.get("fixed", {}).items())
    ax.set_title(f"V_avg against {AXES[axis].split(' [')[0]} ({fixed})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _plane_figure(path: Path, settings: list[SettingSummary], predictor: Predictor) -> None:
    """Fig. 16 style: the (T, D) plane at the campaign's force, the model's impacting region
    and grazing boundary on a fine grid, each setting coloured by its measured V_avg."""
    force = Counter(round(s.force_mN, 4) for s in settings).most_common(1)[0][0]
    points = [s for s in settings if round(s.force_mN, 4) == force]
    periods = np.array([s.period_ms for s in points])
    duties = np.array([s.duty for s in points])
    pad_t, pad_d = 0.06 * np.ptp(periods), 0.06 * np.ptp(duties)
    grid_t = np.linspace(max(periods.min() - pad_t, 1.0), periods.max() + pad_t, PLANE_POINTS)
    grid_d = np.linspace(max(duties.min() - pad_d, 0.01), min(duties.max() + pad_d, 0.99), PLANE_POINTS)
    impacting = np.array([[predictor.predict(t * 1e-3, d, force * 1e-3).impacting for t in grid_t] for d in grid_d], dtype=float)
    fig, ax = plt.subplots(figsize=(7.5, 5.0), dpi=110)
    ax.contourf(grid_t, grid_d, impacting, levels=[-0.5, 0.5, 1.5], colors=["#f4f4f4", "#dde8f6"])
    if 0 < impacting.mean() < 1:
        ax.contour(grid_t, grid_d, impacting, levels=[0.5], colors="tab:blue", linewidths=1.5)
    v = np.array([s.velocity_mm_s for s in points])
    for marker, flag, label in (("^", True, "model: impacting"), ("s", False, "model: non-impacting")):
        chosen = np.array([bool(s.model_impacting) == flag for s in points])
        if chosen.any():
            shown = ax.scatter(periods[chosen], duties[chosen], c=v[chosen], marker=marker, s=70, cmap="viridis",
                               vmin=v.min(), vmax=v.max(), edgecolors="k", label=label)
    fig.colorbar(shown, ax=ax, label="measured V_avg [mm/s]")
    ax.set_xlabel(AXES["period_ms"])
    ax.set_ylabel(AXES["duty"])
    ax.set_title(f"impacting region of the model (shaded) and its grazing boundary, P_d = {force:g} mN")
    ax.legend(fontsize=8, loc="best", framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _spans_plane(settings: list[SettingSummary]) -> bool:
    return len({round(s.period_ms, 4) for s in settings}) > 1 and len({round(s.duty, 4) for s in settings}) > 1


def _history_figure(path: Path, recording, picks: list[dict], predictor: Predictor) -> None:
    fig, axes = plt.subplots(len(picks), 1, figsize=(7.5, 2.6 * len(picks)), dpi=110, squeeze=False)
    tracks = recording.on("/tracking/capsule")
    truths = recording.on("/twin/truth")
    for ax, trial in zip(axes[:, 0], picks):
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
        tm, xm = predictor.displacement(trial["actual_period_ms"] * 1e-3, trial["actual_duty"], trial["force_mN"] * 1e-3,
                                        max(window[1], 0.1), HISTORY_SAMPLE_RATE)
        ax.plot(tm, xm * 1e3, "-", color="tab:blue", lw=1.2, label="model from rest")
        ax.axvspan(*window, color="tab:green", alpha=0.07, label="v_avg window")
        ax.set_title(f"trial {trial['trial']}: T = {trial['actual_period_ms']:.2f} ms, D = {trial['actual_duty']:.3f}, "
                     f"P_d = {trial['force_mN']:.2f} mN; v = {trial['velocity_mm_s']:.2f} mm/s, model {trial['model_velocity_mm_s']:.2f} mm/s",
                     fontsize=9)
        ax.set_ylabel("X_c [mm]")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time since the first pulse [s]")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def with_difference(trial: dict) -> dict:
    """The trial with ``difference_mm_s`` = measured − model v_avg (None when either is missing)."""
    measured, model = trial.get("velocity_mm_s"), trial.get("model_velocity_mm_s")
    return {**trial, "difference_mm_s": None if measured is None or model is None else measured - model}


def _history_picks(trials: list[dict]) -> list[dict]:
    """Up to three trials whose time histories are drawn: the fastest, the median and the slowest."""
    ok = sorted(_measured(trials), key=lambda t: t["velocity_mm_s"])
    if len(ok) <= HISTORY_TRIALS:
        return ok
    return [ok[-1], ok[len(ok) // 2], ok[0]]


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
    return html.escape(str(value))


def _html(comparison: CampaignComparison, trials: list[dict], figures: list[str], name: str) -> str:
    axis = comparison.axis
    unit = {"period_ms": "ms", "duty": "", "force_mN": "mN"}.get(axis or "", "")
    summary = [
        ("trials ok", f"{comparison.trials_ok} of {comparison.trials_total}"),
        ("swept parameter", AXES.get(axis, "none")),
        ("RMS difference measured − model", f"{_fmt(comparison.rms_difference_mm_s)} mm/s"),
        ("fastest progression, measured", f"{_fmt(comparison.fastest_measured, 4)} {unit}"),
        ("fastest progression, model", f"{_fmt(comparison.fastest_model, 4)} {unit}"),
    ]
    setting_cols = ["setting", "period_ms", "duty", "force_mN", "repeats", "velocity_mm_s", "velocity_sd_mm_s",
                    "model_velocity_mm_s", "difference_mm_s", "model_max_force_mN", "model_impacting"]
    trial_cols = ["trial", "setting", "repeat", "actual_period_ms", "actual_duty", "force_mN", "voltage_V", "velocity_mm_s",
                  "velocity_uncertainty_mm_s", "model_velocity_mm_s", "difference_mm_s", "model_impacting", "frames", "frames_lost", "status", "message"]

    def table(rows: list[dict], cols: list[str]) -> str:
        head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
        body = "".join("<tr>" + "".join(f"<td>{_fmt(r.get(c))}</td>" for c in cols) + "</tr>" for r in rows)
        return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"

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
</style></head><body>
<h1>{html.escape(name)}</h1>
<p>Campaign <code>{html.escape(comparison.campaign_id)}</code>: measured average velocity (eq. 14, over each trial's window
after the settle time) against the capsule model's steady-state V_avg at the period, duty and force actually run.</p>
<dl>{''.join(f'<dt>{html.escape(k)}</dt><dd>{v}</dd>' for k, v in summary)}</dl>
{images}
<h2>Settings (repeats pooled: mean ± sample standard deviation)</h2>
{table([asdict(s) for s in comparison.settings], setting_cols)}
<h2>Trials</h2>
{table(trials, trial_cols)}
<p>Files: <a href="results.csv">results.csv</a> (per trial), <a href="settings.csv">settings.csv</a> (per setting),
<a href="summary.json">summary.json</a>.</p>
</body></html>
"""


def build_report(store: RunStore, campaign_id: str, predictor: Predictor) -> Path:
    """Write ``DATA/<id>/report/`` (index.html, PNG figures, CSV, summary.json); returns index.html."""
    row = store.campaign(campaign_id)
    folder = store.campaign_dir(campaign_id) / "report"
    folder.mkdir(parents=True, exist_ok=True)
    trials = [with_difference(t) for t in store.trials(campaign_id)]
    comparison, sweep, curve = compare(store, campaign_id, predictor)
    figures = []
    if comparison.axis:
        _velocity_figure(folder / "velocity.png", comparison, sweep, trials, curve)
        figures.append("velocity.png")
    if _spans_plane(comparison.settings):
        _plane_figure(folder / "plane.png", comparison.settings, predictor)
        figures.append("plane.png")
    picks = _history_picks(trials)
    if picks and Path(row.mcap_path).exists():
        _history_figure(folder / "histories.png", read_recording(row.mcap_path), picks, predictor)
        figures.append("histories.png")
    _write_csv(folder / "results.csv", trials, (*RESULT_COLUMNS, "difference_mm_s"))
    _write_csv(folder / "settings.csv", [asdict(s) for s in comparison.settings], SettingSummary.__dataclass_fields__)
    summary = {**asdict(comparison), "model_curve": curve}
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    (folder / "index.html").write_text(_html(comparison, trials, figures, row.name), encoding="utf-8")
    return folder / "index.html"

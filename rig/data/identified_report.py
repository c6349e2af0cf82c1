"""The report's comparison of the calibrated and the identified model, for a campaign that ran
with a calibration file holding an ``identified`` section (``capsule-rig identify --save``).

Both models are predicted as each trial was measured (from rest, the delivered RL
excitation, over the trial's window): the calibrated one with the file's bench values
(Table 2 where it has none) and the delivered force divided by an identified
``force_scale`` (the force the bench coil model gives), the identified one with the
identified values, their friction law and the delivered force as recorded. A setting is
held out when no trial of the identification's campaigns (those of them in the data
folder) ran at it. All SI inside; mm, mm/s and mN in the figure and the table.
"""

from __future__ import annotations

import html
import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rig.data.agreement import comparable  # noqa: E402
from rig.data.recording import first_message, read_recording  # noqa: E402
from rig.data.store import RunStore, UnknownCampaign  # noqa: E402
from sim_bench.model.velocity_law import VelocityLaw, velocity_law_positions  # noqa: E402
from sim_bench.model.window import capsule_positions  # noqa: E402
from sim_bench.params import Excitation, ModelParams  # noqa: E402

FIGURE = "identified.png"
HISTORY_RATE = 1000.0
"""[Hz] samples of each model's displacement drawn beside a measured history"""


@dataclass(frozen=True)
class Models:
    """The calibrated and the identified model a campaign's recording names."""

    calibrated: ModelParams
    identified: ModelParams
    force_scale: float
    law: VelocityLaw | None
    section: dict
    rows: dict[str, dict]

    @classmethod
    def recorded(cls, mcap_path: str | Path) -> "Models | None":
        """From the campaign's ``/rig/config``; None when its calibration had no identified section."""
        config = first_message(mcap_path, "/rig/config") or {}
        record = config.get("calibration") or {}
        section = record.get("identified")
        if not section:
            return None
        rows = {row["name"]: row for row in record.get("values") or []}
        fields = ModelParams.model_fields
        calibrated = ModelParams(**{**ModelParams().model_dump(), **{n: r["value"] for n, r in rows.items() if n in fields}})
        values = {n: entry["value"] for n, entry in section["values"].items()}
        identified = calibrated.model_copy(update={n: v for n, v in values.items() if n in fields})
        law = None
        if section["friction_law"] == "velocity":
            tied = VelocityLaw.scaled_to(identified)
            law = VelocityLaw(values.get("friction_gain", tied.gain), values.get("friction_exponent", tied.exponent),
                              values.get("friction_offset", tied.offset))
        return cls(calibrated, identified, float(values.get("force_scale", 1.0)), law, section, rows)

    def positions(self, which: str, trial: dict, times: np.ndarray) -> np.ndarray:
        """X_c [m] of ``which`` model ("calibrated" or "identified") at ``times`` [s] of ``trial`` run from rest."""
        force = (trial["delivered_force_mN"] if trial.get("delivered_force_mN") is not None else trial["force_mN"]) * 1e-3
        excitation = Excitation(period=trial["actual_period_ms"] * 1e-3, duty=trial["actual_duty"],
                                force=force / self.force_scale if which == "calibrated" else force,
                                time_constant=(trial.get("coil_time_constant_ms") or 0.0) * 1e-3)
        if which == "identified" and self.law is not None:
            return velocity_law_positions(self.identified, excitation, self.law, times)
        return capsule_positions(self.calibrated if which == "calibrated" else self.identified, excitation, times)

    def window_velocity(self, which: str, trial: dict) -> float:
        """V_avg [m/s] of ``which`` model over ``trial``'s window."""
        window = np.array([trial["window_start_s"], trial["window_end_s"]])
        x0, x1 = self.positions(which, trial, window)
        return float((x1 - x0) / (window[1] - window[0]))


def _key(trial: dict) -> tuple[float, float, float]:
    return round(trial["period_ms"], 4), round(trial["duty"], 4), round(trial["force_mN"], 4)


def _fitted_settings(store: RunStore, campaigns: list[str]) -> set | None:
    """The settings the identification's campaigns ran (None when none of them is in the store)."""
    found, known = set(), False
    for campaign in campaigns:
        try:
            trials = store.trials(campaign)
        except (UnknownCampaign, ValueError):
            continue
        known = True
        found |= {_key(t) for t in trials}
    return found if known else None


def _rms(values: list[float]) -> float | None:
    return float(math.sqrt(np.mean(np.square(values)))) if values else None


def _fmt(value: float | None, digits: int = 4) -> str:
    return "–" if value is None else f"{value:.{digits}g}"


def identified_section(store: RunStore, mcap_path: str, trials: list[dict], picks: list[dict],
                       folder: Path) -> tuple[str, dict] | None:
    """Draw ``identified.png`` into ``folder`` and return the report's HTML for it and its facts
    (RMS of measured − model V_avg over held-out and over all settings, per model, mm/s);
    None when the campaign's calibration had no identified section."""
    models = Models.recorded(mcap_path)
    if models is None:
        return None
    fitted = _fitted_settings(store, models.section["campaigns"])
    by_setting: dict[tuple, list[dict]] = defaultdict(list)
    for trial in comparable(trials):
        by_setting[_key(trial)].append(trial)
    settings = []
    for key, group in sorted(by_setting.items()):
        measured = float(np.mean([t["velocity_mm_s"] for t in group]))
        model = {which: float(np.mean([models.window_velocity(which, t) for t in group])) * 1e3
                 for which in ("calibrated", "identified")}
        held_out = fitted is not None and key not in fitted
        settings.append({"key": key, "measured": measured, **model, "held_out": held_out, "n": len(group)})
    facts = {"friction_law": models.section["friction_law"], "campaigns": models.section["campaigns"],
             "held_out_settings": sum(s["held_out"] for s in settings), "settings": len(settings),
             "held_out_known": fitted is not None}
    for which in ("calibrated", "identified"):
        facts[f"rms_held_out_{which}_mm_s"] = _rms([s["measured"] - s[which] for s in settings if s["held_out"]])
        facts[f"rms_all_{which}_mm_s"] = _rms([s["measured"] - s[which] for s in settings])
    _figure(folder / FIGURE, models, settings, picks, mcap_path)
    return _html(models, facts), facts


def _figure(path: Path, models: Models, settings: list[dict], picks: list[dict], mcap_path: str) -> None:
    """V_avg per setting (measured and both models, held-out settings filled) above the
    displacement histories of ``picks`` against both models."""
    axis = max(range(3), key=lambda i: len({s["key"][i] for s in settings})) if settings else 0
    names = ("period T [ms]", "duty cycle D [-]", "force P_d [mN]")
    fig, axes = plt.subplots(1 + len(picks), 1, figsize=(7.5, 3.2 + 2.4 * len(picks)), dpi=110, squeeze=False)
    ax = axes[0, 0]
    x = np.array([s["key"][axis] for s in settings])
    colours = {"calibrated": "tab:orange", "identified": "tab:blue"}
    for which, marker in (("calibrated", "s"), ("identified", "D")):
        ax.plot(x, [s[which] for s in settings], marker + "-", color=colours[which], ms=4, lw=1, label=f"{which} model")
    held = np.array([s["held_out"] for s in settings], dtype=bool)
    v = np.array([s["measured"] for s in settings])
    ax.plot(x[held], v[held], "o", color="tab:red", ms=6, label="measured mean, held-out setting")
    ax.plot(x[~held], v[~held], "o", color="tab:red", mfc="none", ms=6, label="measured mean, fitted setting")
    ax.set_xlabel(names[axis])
    ax.set_ylabel("V_avg [mm/s]")
    ax.set_title("average velocity: measured, calibrated and identified model (as measured)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    if picks:
        tracks = read_recording(mcap_path, topics=["/tracking/capsule"]).on("/tracking/capsule")
    for ax, trial in zip(axes[1:, 0], picks):
        rows = [m for m in tracks if m["trial"] == trial["trial"] and not m["lost"] and m["x_mm"] is not None]
        t = np.array([m["t_s"] for m in rows])
        if t.size:
            xm = np.array([m["x_mm"] for m in rows])
            ax.plot(t, xm - np.interp(0.0, t, xm), ".", color="tab:red", ms=2.5, label="measured (tracked)")
        times = np.arange(0.0, max(trial["window_end_s"], 0.1), 1.0 / HISTORY_RATE)
        for which in ("calibrated", "identified"):
            ax.plot(times, models.positions(which, trial, times) * 1e3, "-", color=colours[which], lw=1.1,
                    label=f"{which} model")
        ax.set_title(f"trial {trial['trial']}: T = {trial['actual_period_ms']:.2f} ms, D = {trial['actual_duty']:.3f}, "
                     f"P_d = {trial['force_mN']:.2f} mN", fontsize=8)
        ax.set_ylabel("X_c [mm]")
        ax.grid(alpha=0.3)
    if picks:
        axes[1, 0].legend(fontsize=7, loc="upper left")
        axes[-1, 0].set_xlabel("time since the first pulse [s]")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _html(models: Models, facts: dict) -> str:
    rows = []
    for name, entry in models.section["values"].items():
        bench = models.rows.get(name)
        if name == "force_scale":
            calibrated = "1 (the coil model)"
        elif bench is not None:
            calibrated = f"{_fmt(bench['value'], 6)} ± {_fmt(bench.get('uncertainty'), 2)}"
        else:
            calibrated = f"{_fmt(getattr(models.calibrated, name, None), 6)} (Table 2)"
        rows.append(f"<tr><td>{html.escape(name)}</td><td>{calibrated}</td>"
                    f"<td>{_fmt(entry['value'], 6)} ± {_fmt(entry['uncertainty'], 2)}</td><td>{html.escape(entry['unit'])}</td></tr>")
    if facts["held_out_known"]:
        held = f"{facts['held_out_settings']} of {facts['settings']} settings held out (run by none of the identification's campaigns)"
    else:
        held = "the identification's campaigns are not in this data folder: which settings were fitted is not known"
    lines = [
        ("friction law identified", html.escape(facts["friction_law"])),
        ("identified from", html.escape(", ".join(facts["campaigns"]))),
        ("held-out settings", held),
        ("RMS measured − model V_avg, held-out settings",
         f"calibrated {_fmt(facts['rms_held_out_calibrated_mm_s'], 3)} mm/s, identified "
         f"{_fmt(facts['rms_held_out_identified_mm_s'], 3)} mm/s"),
        ("RMS measured − model V_avg, all settings",
         f"calibrated {_fmt(facts['rms_all_calibrated_mm_s'], 3)} mm/s, identified {_fmt(facts['rms_all_identified_mm_s'], 3)} mm/s"),
    ]
    return (f"<h2>Calibrated and identified model</h2>\n<table><thead><tr><th>parameter</th><th>calibrated</th>"
            f"<th>identified</th><th>unit</th></tr></thead><tbody>{''.join(rows)}</tbody></table>\n"
            f"<dl>{''.join(f'<dt>{k}</dt><dd>{v}</dd>' for k, v in lines)}</dl>\n"
            f'<figure><img src="{FIGURE}" alt="{FIGURE}"></figure>\n')

"""The report's figure of an adaptive campaign: the trials in the order the search chose
them, numbered, on top of the model's map over the plan's box, and what it concluded."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from rig.ports.analysis import Predictor
from rig.engine.plan import Adaptive

MAP_POINTS = 31
CURVE_POINTS = 161
LABELS = {"period_ms": "period T [ms]", "duty": "duty cycle D [-]", "force_mN": "force P_d [mN]"}
MEASURED = {"period_ms": "actual_period_ms", "duty": "actual_duty", "force_mN": "force_mN"}


def _at(trial: dict, name: str) -> float:
    value = trial.get(MEASURED[name])
    return float(trial[name] if value is None else value)


def _number(ax, trials: list[dict], xs, ys) -> None:
    for trial, x, y in zip(trials, xs, ys):
        ax.annotate(str(trial["trial"] + 1), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)


def _curve(ax, adaptive: Adaptive, fixed: dict[str, float], tau_ms: float, trials: list[dict], outcome: dict,
           predictor: Predictor) -> None:
    """One free parameter: the model's steady state along it, the trials numbered in order."""
    (name, (low, high)), = adaptive.free.items()
    axis = np.linspace(low, high, CURVE_POINTS)

    def setting(value: float) -> dict[str, float]:
        return {**fixed, name: value}

    model = [predictor.predict(s["period_ms"] * 1e-3, s["duty"], s["force_mN"] * 1e-3, tau_ms * 1e-3).velocity * 1e3
             for s in map(setting, axis)]
    ax.plot(axis, model, color="0.4", lw=1.2, label="model steady state (prior)")
    measured = [t for t in trials if t.get("velocity_mm_s") is not None]
    xs = [_at(t, name) for t in measured]
    ys = [t["velocity_mm_s"] for t in measured]
    ax.errorbar(xs, ys, yerr=[t.get("velocity_uncertainty_mm_s") or 0.0 for t in measured], fmt="o", ms=5,
                color="tab:orange", label="trials, numbered in the order chosen")
    _number(ax, measured, xs, ys)
    if optimum := outcome.get("optimum"):
        ax.errorbar([optimum[name]], [optimum["velocity_mm_s"]], yerr=[1.96 * optimum["velocity_uncertainty_mm_s"]],
                    fmt="*", ms=14, color="tab:red", label="optimum (95 % interval)")
    ax.set_xlabel(LABELS[name])
    ax.set_ylabel("V_avg [mm/s]")


def _plane(ax, adaptive: Adaptive, fixed: dict[str, float], tau_ms: float, trials: list[dict], outcome: dict,
           predictor: Predictor) -> None:
    """Period and duty free: the model's impacting region (boundary) or velocity (max_velocity)
    over the box, the trials numbered in order, D*(T) with its bracket."""
    (t_low, t_high), (d_low, d_high) = adaptive.free["period_ms"], adaptive.free["duty"]
    periods, duties = np.linspace(t_low, t_high, MAP_POINTS), np.linspace(d_low, d_high, MAP_POINTS)
    force = fixed["force_mN"] * 1e-3
    states = [[predictor.predict(t * 1e-3, d, force, tau_ms * 1e-3) for t in periods] for d in duties]
    if adaptive.objective == "boundary":
        impacting = np.array([[s.impacting for s in row] for row in states], dtype=float)
        ax.contourf(periods, duties, impacting, levels=[-0.5, 0.5, 1.5], colors=["#f4f4f4", "#dde8f6"])
        if 0 < impacting.mean() < 1:
            ax.contour(periods, duties, impacting, levels=[0.5], colors="tab:blue", linewidths=1.2)
    else:
        shown = ax.contourf(periods, duties, np.array([[s.velocity * 1e3 for s in row] for row in states]), levels=15,
                            cmap="Greys")
        plt.colorbar(shown, ax=ax, label="model V_avg [mm/s]")
    xs, ys = [_at(t, "period_ms") for t in trials], [_at(t, "duty") for t in trials]
    ax.plot(xs, ys, color="0.6", lw=0.6, zorder=1)
    for flag, marker, label in ((True, "^", "measured: impacting"), (False, "s", "measured: non-impacting"),
                                (None, "o", "measured: cannot tell")):
        chosen = [i for i, t in enumerate(trials) if t.get("impacting_measured") is flag]
        if chosen:
            ax.scatter([xs[i] for i in chosen], [ys[i] for i in chosen], marker=marker, s=36, color="tab:orange",
                       edgecolors="k", zorder=2, label=label)
    _number(ax, trials, xs, ys)
    found = [p for p in outcome.get("boundary") or [] if p.get("duty") is not None]
    if found:
        brackets = np.array([p.get("duty_bracket") or (p["duty"], p["duty"]) for p in found], dtype=float)
        duty = np.array([p["duty"] for p in found])
        ax.errorbar([p["period_ms"] for p in found], duty, yerr=[duty - brackets[:, 0], brackets[:, 1] - duty], fmt="D",
                    color="tab:red", ms=6, capsize=3, zorder=3, label="D*(T) found, with its bracket")
    if optimum := outcome.get("optimum"):
        ax.scatter([optimum["period_ms"]], [optimum["duty"]], marker="*", s=200, color="tab:red", zorder=3,
                   label="optimum")
    ax.set_xlabel(LABELS["period_ms"])
    ax.set_ylabel(LABELS["duty"])


def _order(ax, trials: list[dict], outcome: dict) -> None:
    """More free parameters: each trial's velocity against its place in the order chosen."""
    measured = [t for t in trials if t.get("velocity_mm_s") is not None]
    ax.errorbar([t["trial"] + 1 for t in measured], [t["velocity_mm_s"] for t in measured],
                yerr=[t.get("velocity_uncertainty_mm_s") or 0.0 for t in measured], fmt="o-", color="tab:orange",
                label="trials")
    if optimum := outcome.get("optimum"):
        ax.axhline(optimum["velocity_mm_s"], color="tab:red", ls="--", label="optimum")
    ax.set_xlabel("trial, in the order chosen")
    ax.set_ylabel("V_avg [mm/s]")


def search_figure(path: Path, adaptive: Adaptive, fixed: dict[str, float], tau_ms: float, trials: list[dict],
                  outcome: dict, predictor: Predictor) -> None:
    """Draw the search of an adaptive plan to ``path``; ``fixed`` gives the parameters not in
    the box (edge units: period_ms, duty, force_mN; force_mN as delivered), ``tau_ms`` the
    coil's time constant [ms], ``outcome`` what the plan concluded."""
    fig, ax = plt.subplots(figsize=(7.5, 5.0), dpi=110)
    ok = [t for t in trials if t["status"] == "ok"]
    free = list(adaptive.free)
    if free == ["period_ms", "duty"]:
        _plane(ax, adaptive, fixed, tau_ms, ok, outcome, predictor)
    elif len(free) == 1:
        _curve(ax, adaptive, fixed, tau_ms, ok, outcome, predictor)
    else:
        _order(ax, ok, outcome)
    ax.set_title(f"adaptive {adaptive.objective}: {len(ok)} trial(s), numbered in the order the search chose them",
                 fontsize=9)
    ax.legend(fontsize=8, loc="best", framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

"""Measurement against model, each with its uncertainty: does the campaign agree with the model?

Per setting (the repeats of one period, duty and force):

- **measured**: n, mean, sample standard deviation, standard error and the t-based 95 %
  interval of the trials' v_avg. The standard uncertainty of the mean combines the
  repeats' standard error with the tracker's own uncertainty of the mean (its scale
  error does not average out over repeats); with n = 1 it is the tracker's uncertainty
  alone, labelled ``tracker``.
- **model**: each trial predicted the way it was measured (the delivered RL excitation,
  from rest, over the trial's own window), averaged over the setting's trials; beside it
  the steady state. Its band is a Monte Carlo over the calibration: every parameter with
  a stated standard uncertainty and the delivered force drawn as Gaussians, truncated at
  physical bounds (``draws`` draws, taking the setting's trials in turn, each with its
  own window and delivered force); a stated trial-to-trial spread is drawn on top for
  the band one trial falls in (``model_band68_mm_s``, ``model_band95_mm_s``).
- **agreement**: z = (measured mean − model) / sqrt(u_measured² + u_model²), u_model the
  standard deviation of the draws without the spread (the repeats carry the spread
  themselves; with n = 1 it is added). χ²/dof = Σz² / N over the N settings (nothing is
  fitted). The campaign agrees when every |z| <= :data:`Z_LIMIT` and the χ² tail
  probability is at least :data:`P_LIMIT`.
"""

from __future__ import annotations

import math
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from sim_bench.model.window import window_velocity
from sim_bench.params import Excitation, ModelParams

DRAWS = 200
Z_LIMIT = 3.0
P_LIMIT = 0.01
WORKERS = 2
POSITIVE = ("m_magnet", "m_capsule", "k", "k1", "k2", "g")
"""Parameters that must stay > 0 in a draw (the others >= 0)."""


@dataclass(frozen=True)
class SettingAgreement:
    """One setting compared, edge units."""

    setting: int
    period_ms: float
    duty: float
    force_mN: float
    delivered_force_mN: float | None
    n: int
    measured_mean_mm_s: float
    measured_sd_mm_s: float | None
    measured_sem_mm_s: float
    measured_ci95_mm_s: tuple[float, float]
    measured_uncertainty_from: str
    model_mm_s: float
    model_steady_state_mm_s: float | None
    model_sd_mm_s: float
    model_band68_mm_s: tuple[float, float]
    model_band95_mm_s: tuple[float, float]
    z: float | None


@dataclass(frozen=True)
class Agreement:
    """A campaign compared with the model."""

    settings: list[SettingAgreement]
    chi2_per_dof: float | None
    dof: int
    p_value: float | None
    agree: bool
    criterion: str
    band: str

    def to_json(self) -> dict:
        """The documented object of ``capsule-rig runs compare --json`` and ``GET /campaigns/{id}/comparison``."""
        out = asdict(self)
        out["settings"] = [{k: list(v) if isinstance(v, tuple) else v for k, v in s.items()} for s in out["settings"]]
        return out


@dataclass(frozen=True)
class Calibration:
    """The model's parameters with their standard uncertainties and trial-to-trial spreads (SI, by field name)."""

    params: ModelParams
    uncertainties: dict[str, float]
    spreads: dict[str, float]


def _draw_params(calibration: Calibration, rng: np.random.Generator, n: int, with_spread: bool) -> list[ModelParams]:
    base = calibration.params.model_dump()
    names = sorted(set(calibration.uncertainties) | (set(calibration.spreads) if with_spread else set()))
    names = [name for name in names if name in base]
    columns = {}
    for name in names:
        sigma = math.hypot(calibration.uncertainties.get(name, 0.0), calibration.spreads.get(name, 0.0) if with_spread else 0.0)
        values = base[name] + sigma * rng.standard_normal(n)
        low = np.finfo(float).tiny if name in POSITIVE else 0.0
        columns[name] = np.maximum(values, low)
    return [ModelParams(**{**base, **{name: float(columns[name][i]) for name in names}}) for i in range(n)]


def _trial_model(params: ModelParams, trial: dict, force: float) -> float:
    excitation = Excitation(period=trial["actual_period_ms"] * 1e-3, duty=trial["actual_duty"], force=force,
                            time_constant=(trial.get("coil_time_constant_ms") or 0.0) * 1e-3)
    return window_velocity(params, excitation, (trial["window_start_s"], trial["window_end_s"]))


def _force(trial: dict) -> tuple[float, float]:
    """Delivered force and its standard uncertainty [N]; the requested force when none was recorded."""
    if trial.get("delivered_force_mN") is None:
        return trial["force_mN"] * 1e-3, 0.0
    return trial["delivered_force_mN"] * 1e-3, (trial.get("delivered_force_uncertainty_mN") or 0.0) * 1e-3


def _measured(rows: list[dict]) -> tuple[float, float | None, float, tuple[float, float], str]:
    v = np.array([r["velocity_mm_s"] for r in rows], dtype=float)
    tracker = np.array([r["velocity_uncertainty_mm_s"] or 0.0 for r in rows], dtype=float)
    n, mean = v.size, float(v.mean())
    tracker_mean = float(np.sqrt(np.mean(tracker**2)) / math.sqrt(n))
    if n == 1:
        return mean, None, tracker_mean, (mean - 1.96 * tracker_mean, mean + 1.96 * tracker_mean), "tracker"
    sd = float(v.std(ddof=1))
    sem = math.hypot(sd / math.sqrt(n), tracker_mean)
    half = float(stats.t.ppf(0.975, n - 1)) * sem
    return mean, sd, sem, (mean - half, mean + half), "repeats"


def _setting(calibration: Calibration, rows: list[dict], draws: int, seed: int) -> SettingAgreement:
    rng = np.random.default_rng(seed)
    reference = rows[0]
    forces = [_force(r) for r in rows]
    model = float(np.mean([_trial_model(calibration.params, r, f) for r, (f, _) in zip(rows, forces)])) * 1e3
    force = float(np.mean([f for f, _ in forces]))
    has_spread = bool(calibration.spreads)

    def sample(with_spread: bool) -> np.ndarray:
        params = _draw_params(calibration, rng, draws, with_spread)
        trials = [i % len(rows) for i in range(draws)]
        normal = rng.standard_normal(draws)
        drawn_forces = [max(forces[t][0] + forces[t][1] * z, 0.0) for t, z in zip(trials, normal)]
        return np.array([_trial_model(p, rows[t], f) for p, t, f in zip(params, trials, drawn_forces)]) * 1e3

    no_spread = sample(False)
    band = sample(True) if has_spread else no_spread
    mean, sd, sem, ci, source = _measured(rows)
    u_model = float(np.std(no_spread, ddof=1))
    u_spread = math.sqrt(max(float(np.var(band, ddof=1)) - u_model**2, 0.0)) if source == "tracker" else 0.0
    combined = math.sqrt(sem**2 + u_model**2 + u_spread**2)
    steady = [r.get("model_steady_state_mm_s") for r in rows if r.get("model_steady_state_mm_s") is not None]
    return SettingAgreement(
        setting=int(reference["setting"]),
        period_ms=float(np.mean([r["actual_period_ms"] for r in rows])),
        duty=float(np.mean([r["actual_duty"] for r in rows])),
        force_mN=float(reference["force_mN"]),
        delivered_force_mN=None if reference.get("delivered_force_mN") is None else force * 1e3,
        n=len(rows),
        measured_mean_mm_s=mean,
        measured_sd_mm_s=sd,
        measured_sem_mm_s=sem,
        measured_ci95_mm_s=ci,
        measured_uncertainty_from=source,
        model_mm_s=model,
        model_steady_state_mm_s=float(np.mean(steady)) if steady else None,
        model_sd_mm_s=u_model,
        model_band68_mm_s=(float(np.percentile(band, 16)), float(np.percentile(band, 84))),
        model_band95_mm_s=(float(np.percentile(band, 2.5)), float(np.percentile(band, 97.5))),
        z=(mean - model) / combined if combined > 0 else None,
    )


def comparable(trials: list[dict]) -> list[dict]:
    """The trials that ran to the end with a velocity, a period and duty read back and a window."""
    return [t for t in trials if t["status"] == "ok" and t.get("velocity_mm_s") is not None and t.get("actual_period_ms")
            and t.get("actual_duty") and t.get("window_end_s") is not None and t["window_end_s"] > t["window_start_s"]]


def compare_with_model(trials: list[dict], calibration: Calibration, draws: int = DRAWS, seed: int = 0) -> Agreement:
    """Every setting of ``trials`` (``/trial/result`` rows with ``window_start_s``,
    ``window_end_s``) against the model with ``calibration``'s parameters and uncertainties."""
    groups: dict[int, list[dict]] = defaultdict(list)
    for trial in comparable(trials):
        groups[int(trial["setting"])].append(trial)
    with ThreadPoolExecutor(WORKERS) as pool:
        settings = list(pool.map(lambda item: _setting(calibration, item[1], draws, seed + item[0]), sorted(groups.items())))
    zs = [s.z for s in settings if s.z is not None]
    dof = len(zs)
    chi2 = float(np.sum(np.square(zs))) if zs else None
    p_value = float(stats.chi2.sf(chi2, dof)) if zs else None
    agree = bool(zs) and max(abs(z) for z in zs) <= Z_LIMIT and p_value >= P_LIMIT
    return Agreement(
        settings=settings,
        chi2_per_dof=None if chi2 is None else chi2 / dof,
        dof=dof,
        p_value=p_value,
        agree=agree,
        criterion=f"every |z| <= {Z_LIMIT:g} and P(chi2 >= observed) >= {P_LIMIT:g}",
        band=f"Monte Carlo, {draws} draws of the calibrated parameters and the delivered force",
    )

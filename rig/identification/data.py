"""What identification fits: each recorded trial's displacement history and V_avg, in SI.

From a campaign's recording: the tracked frames (``/tracking/capsule``: ``t_s`` since
the first pulse, ``x_mm``, the tracker's ``uncertainty_mm``) from the first pulse to the
end of the drive (``/trial/spec`` ``duration_s``), lost frames and frames without a
position or uncertainty left out; from the run index: the delivered excitation
(``actual_period_ms``, ``actual_duty``, ``delivered_force_mN`` else the requested force,
``coil_time_constant_ms``) and V_avg over the trial's window with its uncertainty.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.data.agreement import comparable
from rig.data.recording import read_recording
from rig.data.store import RunStore
from sim_bench.params import Excitation


@dataclass(frozen=True)
class TrialHistory:
    """One trial as identification sees it (SI): the excitation it was driven with, the
    tracked displacement ``x`` [m] with standard uncertainty ``sigma`` [m] at ``times`` [s]
    since the first pulse (empty when the recording has no frames), and V_avg [m/s] with
    its uncertainty over ``window`` [s]."""

    campaign: str
    trial: int
    setting: tuple[float, float, float]
    excitation: Excitation
    times: np.ndarray
    x: np.ndarray
    sigma: np.ndarray
    window: tuple[float, float]
    velocity: float
    velocity_sigma: float

    @property
    def has_history(self) -> bool:
        """True when there are at least three tracked frames to fit."""
        return self.times.size >= 3


def history_from_result(campaign: str, result: dict, frames: list[dict], duration: float | None) -> TrialHistory:
    """A :class:`TrialHistory` from a ``/trial/result`` row and its ``/tracking/capsule`` frames."""
    usable = [f for f in frames if not f.get("lost") and f.get("x_mm") is not None and (f.get("uncertainty_mm") or 0) > 0
              and f["t_s"] >= 0 and (duration is None or f["t_s"] <= duration + 1e-9)]
    usable.sort(key=lambda f: f["t_s"])
    force_mN = result["delivered_force_mN"] if result.get("delivered_force_mN") is not None else result["force_mN"]
    excitation = Excitation(period=result["actual_period_ms"] * 1e-3, duty=result["actual_duty"], force=force_mN * 1e-3,
                            time_constant=(result.get("coil_time_constant_ms") or 0.0) * 1e-3)
    return TrialHistory(
        campaign=campaign,
        trial=int(result["trial"]),
        setting=(round(result["period_ms"], 6), round(result["duty"], 6), round(result["force_mN"], 6)),
        excitation=excitation,
        times=np.array([f["t_s"] for f in usable], dtype=float),
        x=np.array([f["x_mm"] for f in usable], dtype=float) * 1e-3,
        sigma=np.array([f["uncertainty_mm"] for f in usable], dtype=float) * 1e-3,
        window=(float(result["window_start_s"]), float(result["window_end_s"])),
        velocity=result["velocity_mm_s"] * 1e-3,
        velocity_sigma=(result.get("velocity_uncertainty_mm_s") or 0.0) * 1e-3,
    )


def campaign_histories(store: RunStore, campaign_id: str) -> list[TrialHistory]:
    """Every comparable trial of a recorded campaign (``ok``, with a velocity, a read-back
    period and duty and a window), with its tracked frames when the recording has them."""
    row = store.campaign(campaign_id)
    trials = comparable(store.trials(campaign_id))
    frames: dict[int, list[dict]] = defaultdict(list)
    durations: dict[int, float] = {}
    if Path(row.mcap_path).is_file():
        recording = read_recording(row.mcap_path, ("/tracking/capsule", "/trial/spec"))
        for frame in recording.on("/tracking/capsule"):
            frames[int(frame["trial"])].append(frame)
        durations = {int(spec["trial"]): float(spec["duration_s"]) for spec in recording.on("/trial/spec")}
    return [history_from_result(campaign_id, t, frames[int(t["trial"])], durations.get(int(t["trial"]))) for t in trials]

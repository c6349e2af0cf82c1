"""A campaign run with an identified calibration: the report's calibrated-against-identified
section, the calibration recorded with its identified section, and the twin's world kept
on the bench values."""

import json
from datetime import datetime, timezone

import numpy as np
import pytest

from calibration.file import CalibrationFile, CalibrationValue, IdentifiedSection, IdentifiedValue
from rig.assemble import calibration_record, coil_calibration, twin_physics
from rig.config import RigConfig
from sim_bench.model.window import capsule_positions
from sim_bench.params import Excitation, ModelParams

BENCH_K = 62.5
IDENTIFIED = {"k": (74.4, 0.2, "N/m"), "mu": (0.21, 0.002, "1"), "force_scale": (0.9, 0.01, "1")}
FITTED_PERIODS = (30.0,)
HELD_OUT_PERIODS = (45.0,)


def _calibration(campaigns: list[str]) -> CalibrationFile:
    date = datetime(2026, 5, 1, tzinfo=timezone.utc)
    return CalibrationFile(
        values={"k": CalibrationValue(value=BENCH_K, uncertainty=0.3, unit="N/m", method="spring test", date=date)},
        identified=IdentifiedSection(
            values={n: IdentifiedValue(value=v, uncertainty=u, unit=unit) for n, (v, u, unit) in IDENTIFIED.items()},
            friction_law="coulomb", campaigns=campaigns, software_version="test", date=date))


def _trial(n: int, setting: int, period_ms: float, velocity_mm_s: float) -> dict:
    return {"trial": n, "setting": setting, "repeat": 0, "period_ms": period_ms, "duty": 0.8, "force_mN": 6.8,
            "actual_period_ms": period_ms, "actual_duty": 0.8, "velocity_mm_s": velocity_mm_s,
            "velocity_uncertainty_mm_s": 0.05, "model_velocity_mm_s": 4.0, "model_max_force_mN": 12.0,
            "model_impacting": False, "status": "ok", "delivered_force_mN": 7.0, "delivered_force_uncertainty_mN": 0.02,
            "coil_time_constant_ms": 1.27, "model_steady_state_mm_s": 4.0, "window_s": [0.3, 1.2], "frames": 30,
            "frames_lost": 0, "message": ""}


def _identified_motion(period_ms: float, times: np.ndarray) -> np.ndarray:
    """X_c [m] of the identified model at ``times`` [s]: its k and mu, the delivered 7 mN."""
    params = ModelParams(k=BENCH_K).model_copy(update={"k": 74.4, "mu": 0.21})
    return capsule_positions(params, Excitation(period=period_ms * 1e-3, duty=0.8, force=7.0e-3, time_constant=1.27e-3),
                             times)


def _campaign(store, name: str, periods, calibration: dict | None) -> str:
    from rig.data.recording import CampaignRecorder
    from rig.data.store import new_campaign_id

    campaign_id = new_campaign_id(name)
    row = store.create_campaign(campaign_id, name, "sim", {"name": name}, len(periods))
    recorder = CampaignRecorder(row.mcap_path)
    recorder.write("/rig/config", {"model_params": ModelParams(k=74.4, mu=0.21).model_dump(),
                                   "calibration": calibration or {"values": []}})
    times = np.arange(0.0, 1.2, 1 / 60)
    for n, period_ms in enumerate(periods):
        x = _identified_motion(period_ms, times)
        for t, xc in zip(times, x):
            recorder.write("/tracking/capsule", {"trial": n, "t_s": float(t), "x_mm": float(xc * 1e3), "y_mm": 0.0,
                                                 "confidence": 1.0, "uncertainty_mm": 0.02, "lost": False})
    recorder.close()
    for n, period_ms in enumerate(periods):
        x0, x1 = _identified_motion(period_ms, np.array([0.3, 1.2]))
        store.record_trial(campaign_id, _trial(n, n, period_ms, (x1 - x0) / 0.9 * 1e3))
    return campaign_id


def test_the_report_shows_both_models_and_the_identified_one_closer_on_held_out_settings(tmp_path, monkeypatch):
    import cv2

    from rig.data.compare import build_report
    from rig.data.store import RunStore
    from rig.ports.prediction import ModelPredictor

    monkeypatch.setattr("rig.data.sweep_model.BUDGET_S", 2.0)
    store = RunStore(tmp_path)
    fitted = _campaign(store, "fitted", FITTED_PERIODS, None)
    config = RigConfig(model={"calibration": str(_calibration([fitted]).save(tmp_path / "identified.json"))})
    record = calibration_record(config, coil_calibration(config))
    checked = _campaign(store, "checked", FITTED_PERIODS + HELD_OUT_PERIODS, record)
    page = build_report(store, checked, ModelPredictor(ModelParams(k=74.4, mu=0.21)), draws=12)
    text = page.read_text()
    summary = json.loads((page.parent / "summary.json").read_text())["identified"]
    assert "Calibrated and identified model" in text and "identified.png" in text
    assert cv2.imread(str(page.parent / "identified.png")) is not None
    assert f"{BENCH_K:g} ± 0.3" in text and "74.4 ± 0.2" in text
    assert summary["held_out_settings"] == len(HELD_OUT_PERIODS) and summary["settings"] == 2
    assert summary["rms_held_out_identified_mm_s"] == pytest.approx(0.0, abs=1e-6)
    assert summary["rms_held_out_calibrated_mm_s"] > 0.1


def test_a_report_without_an_identified_calibration_has_no_such_section(tmp_path, monkeypatch):
    from rig.data.compare import build_report
    from rig.data.store import RunStore
    from rig.ports.prediction import ModelPredictor

    monkeypatch.setattr("rig.data.sweep_model.BUDGET_S", 2.0)
    store = RunStore(tmp_path)
    campaign = _campaign(store, "plain", FITTED_PERIODS, None)
    page = build_report(store, campaign, ModelPredictor(ModelParams()), draws=12)
    assert "Calibrated and identified model" not in page.read_text()
    assert json.loads((page.parent / "summary.json").read_text())["identified"] is None


def test_the_twin_world_keeps_the_bench_values_and_coil_of_an_identified_calibration(tmp_path):
    identified = RigConfig(model={"calibration": str(_calibration(["c"]).save(tmp_path / "identified.json"))})
    bench = RigConfig(model={"calibration": str(_calibration(["c"]).model_copy(update={"identified": None})
                                                .save(tmp_path / "bench.json"))})
    coil = coil_calibration(identified)
    assert identified.model_params().k == pytest.approx(74.4)
    assert coil.drive.magnet.moment == pytest.approx(0.9 * coil_calibration(bench).drive.magnet.moment)
    params, drive = twin_physics(identified, coil)
    assert params == bench.model_params() and params.k == pytest.approx(BENCH_K)
    assert drive.magnet.moment == pytest.approx(coil_calibration(bench).drive.magnet.moment)
    assert calibration_record(identified, coil)["identified"]["values"]["k"]["value"] == pytest.approx(74.4)

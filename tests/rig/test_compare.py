import json
from types import SimpleNamespace

import pytest

from rig.data.compare import delivered_excitation, swept_axis, verdict, with_difference


def trial(n, setting, period_ms, duty, v, model=4.0, status="ok", delivered=7.1, tau=1.2):
    return {"trial": n, "setting": setting, "repeat": n % 2, "period_ms": period_ms, "duty": duty, "force_mN": 6.8,
            "actual_period_ms": period_ms, "actual_duty": duty, "velocity_mm_s": v, "velocity_uncertainty_mm_s": 0.05,
            "model_velocity_mm_s": model, "model_max_force_mN": 12.0, "model_impacting": False, "status": status,
            "delivered_force_mN": delivered, "delivered_force_uncertainty_mN": None if delivered is None else 0.02,
            "coil_time_constant_ms": tau, "model_steady_state_mm_s": None if delivered is None else model}


def setting(n, period_ms, duty, force_mN=6.8):
    return SimpleNamespace(setting=n, period_ms=period_ms, duty=duty, force_mN=force_mN)


def test_the_difference_is_measured_minus_model_and_missing_when_either_is():
    assert with_difference(trial(0, 0, 40, 0.8, 3.0))["difference_mm_s"] == pytest.approx(-1.0)
    assert with_difference(trial(1, 0, 40, 0.8, None, status="failed"))["difference_mm_s"] is None


def test_the_swept_parameter_is_found_with_the_others_held():
    duty_sweep = [setting(i, 50, d) for i, d in enumerate([0.2, 0.4, 0.6, 0.8])] + [setting(9, 30, 0.3)]
    axis, sweep = swept_axis(duty_sweep)
    assert axis == "duty" and [s.duty for s in sweep] == [0.2, 0.4, 0.6, 0.8]
    assert swept_axis([setting(0, 30, 0.8)]) == (None, [])


def test_the_delivered_excitation_falls_back_to_the_requested_force_and_a_rectangle():
    assert delivered_excitation([trial(0, 0, 30, 0.8, 1.0), trial(1, 0, 30, 0.8, 1.0, delivered=7.3, tau=1.4)]) == \
        pytest.approx((7.2, 1.3))
    assert delivered_excitation([trial(0, 0, 30, 0.8, 1.0, delivered=None, tau=None)]) == pytest.approx((6.8, 0.0))


def _store(tmp_path, name, rows):
    from rig.data.recording import CampaignRecorder
    from rig.data.store import RunStore, new_campaign_id
    from sim_bench.params import ModelParams

    store = RunStore(tmp_path)
    campaign_id = new_campaign_id(name)
    row = store.create_campaign(campaign_id, name, "sim", {"name": name}, len(rows))
    recorder = CampaignRecorder(row.mcap_path)
    recorder.write("/rig/config", {"model_params": ModelParams().model_dump(),
                                   "calibration": {"values": [{"name": "k", "uncertainty": 0.5}]}})
    recorder.close()
    for r in rows:
        store.record_trial(campaign_id, {**r, "window_s": [0.2, 1.0], "frames": 30, "frames_lost": 0, "message": ""})
    return store, campaign_id


def _report(store, campaign_id):
    from rig.data.compare import build_report
    from rig.ports.prediction import ModelPredictor
    from sim_bench.params import ModelParams

    page = build_report(store, campaign_id, ModelPredictor(ModelParams()), draws=12)
    return page, json.loads((page.parent / "summary.json").read_text())


@pytest.fixture
def short_branch(monkeypatch):
    monkeypatch.setattr("rig.data.sweep_model.BUDGET_S", 2.0)


def test_report_of_a_period_duty_grid_has_the_verdict_the_band_the_residuals_and_the_plane(tmp_path, short_branch):
    import cv2

    from rig.data.campaign_comparison import compare_campaign

    rows = [trial(n, n, period, duty, 1.0 + n) for n, (period, duty) in enumerate([(30, 0.3), (30, 0.8), (50, 0.3), (50, 0.8)])]
    store, campaign_id = _store(tmp_path, "grid", rows)
    page, summary = _report(store, campaign_id)
    text = page.read_text()
    for figure in ("plane.png", "velocity.png", "residuals.png", "histories.png"):
        assert figure in text and cv2.imread(str(page.parent / figure)) is not None, figure
    agreement = compare_campaign(store, campaign_id, draws=12)
    assert summary["agreement"]["dof"] == agreement.dof == 4
    assert summary["agreement"]["chi2_per_dof"] == pytest.approx(agreement.chi2_per_dof)
    assert verdict(agreement) in text.replace("&lt;", "<").replace("&gt;", ">")
    assert summary["model_curve"]["force_mN"] == pytest.approx(7.1)
    assert summary["model_curve"]["time_constant_ms"] == pytest.approx(1.2)
    assert (page.parent / "results.csv").read_text().splitlines()[0].endswith("difference_mm_s")
    header = (page.parent / "settings.csv").read_text().splitlines()[0].split(",")
    assert {"delivered_force_mN", "n", "measured_sem_mm_s", "measured_ci95_mm_s_lo", "model_band95_mm_s_hi", "z"} <= set(header)


def test_report_of_one_setting_with_a_failed_trial_recorded_before_delivered_force(tmp_path, short_branch):
    rows = [trial(0, 0, 40, 0.8, 3.0, delivered=None, tau=None), trial(1, 0, 40, 0.8, None, status="failed", delivered=None, tau=None)]
    store, campaign_id = _store(tmp_path, "one", rows)
    page, summary = _report(store, campaign_id)
    [only] = summary["agreement"]["settings"]
    assert only["n"] == 1 and only["measured_uncertainty_from"] == "tracker" and only["delivered_force_mN"] is None
    assert summary["axis"] is None and summary["model_curve"] is None
    assert "residuals.png" in page.read_text() and "velocity.png" not in page.read_text()


def test_report_of_a_campaign_whose_trials_all_failed_says_nothing_could_be_compared(tmp_path):
    store, campaign_id = _store(tmp_path, "failed", [trial(0, 0, 40, 0.8, None, status="failed")])
    page, summary = _report(store, campaign_id)
    assert summary["agreement"]["dof"] == 0 and "no setting could be compared" in page.read_text()

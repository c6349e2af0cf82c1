import pytest

from rig.compare import summarise, swept_axis, with_difference


def trial(n, setting, period_ms, duty, v, model=4.0, status="ok"):
    return {"trial": n, "setting": setting, "repeat": n % 2, "period_ms": period_ms, "duty": duty, "force_mN": 6.8,
            "actual_period_ms": period_ms, "actual_duty": duty, "velocity_mm_s": v, "velocity_uncertainty_mm_s": 0.05,
            "model_velocity_mm_s": model, "model_max_force_mN": 12.0, "model_impacting": False, "status": status}


def test_repeats_pool_to_mean_and_sample_sd_and_failures_are_left_out():
    trials = [trial(0, 0, 30, 0.8, 5.0), trial(1, 0, 30, 0.8, 6.0), trial(2, 1, 40, 0.8, 3.0),
              trial(3, 1, 40, 0.8, None, status="failed")]
    first, second = summarise(trials)
    assert first.repeats == 2 and first.velocity_mm_s == pytest.approx(5.5)
    assert first.velocity_sd_mm_s == pytest.approx(0.7071, rel=1e-3)
    assert first.difference_mm_s == pytest.approx(1.5)
    assert second.repeats == 1 and second.velocity_sd_mm_s == 0.05
    assert with_difference(trials[2])["difference_mm_s"] == pytest.approx(-1.0)
    assert with_difference(trials[3])["difference_mm_s"] is None


def test_the_swept_parameter_is_found_with_the_others_held():
    duty_sweep = [trial(i, i, 50, d, 1.0 + d) for i, d in enumerate([0.2, 0.4, 0.6, 0.8])] + [trial(9, 9, 30, 0.3, 2.0)]
    axis, sweep = swept_axis(summarise(duty_sweep))
    assert axis == "duty" and [s.duty for s in sweep] == [0.2, 0.4, 0.6, 0.8]
    assert swept_axis(summarise([trial(0, 0, 30, 0.8, 1.0)])) == (None, [])


def test_report_of_a_period_duty_grid_has_the_plane_figure(tmp_path):
    import cv2

    from rig.compare import build_report
    from rig.prediction import ModelPredictor
    from rig.store import RunStore, new_campaign_id
    from sim_bench.params import ModelParams

    store = RunStore(tmp_path)
    campaign_id = new_campaign_id("grid")
    store.create_campaign(campaign_id, "grid", "sim", {"name": "grid"}, 4)
    for n, (period, duty) in enumerate([(30, 0.3), (30, 0.8), (50, 0.3), (50, 0.8)]):
        row = trial(n, n, period, duty, 1.0 + n)
        store.record_trial(campaign_id, {**row, "window_s": [0.2, 1.0], "frames": 30, "frames_lost": 0, "message": ""})
    page = build_report(store, campaign_id, ModelPredictor(ModelParams()))
    assert "plane.png" in page.read_text() and "velocity.png" in page.read_text()
    assert cv2.imread(str(page.parent / "plane.png")) is not None
    assert (page.parent / "results.csv").read_text().splitlines()[0].endswith("difference_mm_s")

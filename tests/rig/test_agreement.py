"""Measurement against model with uncertainties: z, chi2/dof, the verdict and the band."""

import numpy as np
import pytest

from rig.data.agreement import Calibration, compare_with_model
from sim_bench.model.window import window_velocity
from sim_bench.params import Excitation, ModelParams

TAU_MS = 1.3


def _trials(params: ModelParams, periods_ms, repeats: int, noise_mm_s: float, seed: int, force_mN: float = 7.1,
            scale: float = 1.0) -> list[dict]:
    rng = np.random.default_rng(seed)
    rows = []
    for setting, period_ms in enumerate(periods_ms):
        excitation = Excitation(period=period_ms * 1e-3, duty=0.8, force=force_mN * 1e-3, time_constant=TAU_MS * 1e-3)
        truth = window_velocity(params, excitation, (0.4, 1.6)) * 1e3 * scale
        for repeat in range(repeats):
            rows.append({
                "trial": len(rows), "setting": setting, "repeat": repeat, "period_ms": period_ms, "duty": 0.8,
                "force_mN": 6.8, "actual_period_ms": period_ms, "actual_duty": 0.8, "status": "ok",
                "velocity_mm_s": truth + noise_mm_s * rng.standard_normal(), "velocity_uncertainty_mm_s": noise_mm_s,
                "delivered_force_mN": force_mN, "delivered_force_uncertainty_mN": 0.01, "coil_time_constant_ms": TAU_MS,
                "window_start_s": 0.4, "window_end_s": 1.6, "model_steady_state_mm_s": None,
            })
    return rows


def test_a_measurement_made_by_the_model_agrees_and_one_off_by_a_fifth_does_not():
    params = ModelParams()
    calibration = Calibration(params, {"k": 0.5, "mu": 0.002}, {})
    same = compare_with_model(_trials(params, [30.0, 40.0, 60.0], 3, 0.02, seed=1), calibration, draws=60)
    assert same.agree, same
    assert all(abs(s.z) < 3 for s in same.settings) and same.chi2_per_dof < 5
    setting = same.settings[0]
    assert setting.n == 3 and setting.measured_uncertainty_from == "repeats"
    assert setting.measured_ci95_mm_s[0] < setting.measured_mean_mm_s < setting.measured_ci95_mm_s[1]
    assert setting.model_band95_mm_s[0] <= setting.model_band68_mm_s[0] <= setting.model_band68_mm_s[1] <= setting.model_band95_mm_s[1]
    off = compare_with_model(_trials(params, [30.0, 40.0, 60.0], 3, 0.02, seed=1, scale=0.8), calibration, draws=60)
    assert not off.agree and off.chi2_per_dof > 10


def test_a_stiffer_spring_than_the_calibration_says_is_found_out():
    truth = ModelParams(k=62.0 * 1.2)
    calibration = Calibration(ModelParams(), {"k": 0.6}, {})
    result = compare_with_model(_trials(truth, [30.0, 40.0, 50.0], 2, 0.01, seed=2), calibration, draws=40)
    assert not result.agree and result.chi2_per_dof > 10


def test_one_repeat_is_judged_by_the_trackers_uncertainty_and_the_spread_widens_the_band():
    params = ModelParams()
    trials = _trials(params, [40.0], 1, 0.05, seed=3)
    plain = compare_with_model(trials, Calibration(params, {}, {}), draws=50)
    spread = compare_with_model(trials, Calibration(params, {}, {"mu": 0.01}), draws=50)
    [a], [b] = plain.settings, spread.settings
    assert a.measured_uncertainty_from == "tracker" and a.measured_sem_mm_s == pytest.approx(0.05)
    assert a.measured_sd_mm_s is None
    width = lambda s: s.model_band95_mm_s[1] - s.model_band95_mm_s[0]
    assert width(b) > 3 * width(a)
    assert abs(b.z) <= abs(a.z) + 1e-12


def test_failed_trials_and_trials_without_a_window_are_left_out():
    params = ModelParams()
    trials = _trials(params, [40.0], 2, 0.02, seed=4)
    trials.append({**trials[0], "trial": 2, "status": "failed", "velocity_mm_s": None})
    trials.append({**trials[0], "trial": 3, "window_end_s": None})
    result = compare_with_model(trials, Calibration(params, {}, {}), draws=20)
    assert result.settings[0].n == 2
    assert result.to_json()["settings"][0]["measured_ci95_mm_s"] == list(result.settings[0].measured_ci95_mm_s)

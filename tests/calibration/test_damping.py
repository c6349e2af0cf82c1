import math

import numpy as np
import pytest

from calibration import CalibrationError
from calibration.coverage import coverage
from calibration.damping import fit_damping
from sim_bench.calibration_data import damping_data


def fit(data, mass=5e-3, **options):
    t, x_mm = data.rows.T
    return fit_damping(t, x_mm * 1e-3, mass, **options)


def test_recovers_c_within_uncertainty_and_agrees_with_least_squares():
    data = damping_data(np.random.default_rng(4))
    result = fit(data)
    c = result.headline
    assert abs(c.value - 0.0156) < c.coverage_factor * c.uncertainty
    ls = result.details["least_squares"]
    assert ls["agrees_with_decrement"] and abs(ls["c"] - 0.0156) < 3 * ls["uncertainty"]
    assert result.details["omega_n_rad_s"] == pytest.approx(data.truth["omega_n"], rel=1e-3)
    assert result.details["release_time_s"] == pytest.approx(0.2, abs=2e-3)


def test_exact_zeta_and_small_damping_form():
    result = fit(damping_data(np.random.default_rng(1)))
    delta = result.details["logarithmic_decrement"]
    assert result.details["zeta"] == pytest.approx(delta / math.sqrt(4 * math.pi**2 + delta**2))
    assert result.details["zeta_small_damping"] == pytest.approx(delta / (2 * math.pi))
    n_cycles = result.details["logarithmic_decrement_over_n_cycles"]
    assert n_cycles["n"] >= 10 and n_cycles["delta"] == pytest.approx(delta, rel=0.02)


def test_heavy_damping_needs_the_exact_relation():
    # zeta = 0.2: the small-damping form delta/2pi is 2 % off; the exact one is not
    mass, k = 5e-3, 62.0
    c = 0.2 * 2 * math.sqrt(k * mass)
    result = fit(damping_data(np.random.default_rng(0), damping=c, stiffness=k, noise=1e-6, outliers=0), mass)
    assert result.headline.value == pytest.approx(c, rel=5e-3)
    assert result.details["zeta"] == pytest.approx(0.2, rel=5e-3)
    assert result.details["zeta_small_damping"] > 0.2 * 1.015


def test_table2_damping_within_2_percent():
    result = fit(damping_data(np.random.default_rng(7), damping=0.0156, stiffness=62.0))
    assert result.headline.value == pytest.approx(0.0156, rel=0.02)


def test_95_percent_interval_covers_the_truth_90_to_99_percent_of_100_seeds():
    result = coverage("c", range(100))
    assert 90 <= result.hits <= 99
    assert abs(result.z_mean) < 0.3 and 0.85 < result.z_sd < 1.2


def test_mass_uncertainty_propagates():
    data = damping_data(np.random.default_rng(3))
    plain, uncertain = fit(data), fit(data, mass_uncertainty=0.05e-3)
    assert uncertain.headline.uncertainty == pytest.approx(
        math.hypot(plain.headline.uncertainty, 0.01 * plain.headline.value), rel=1e-6)


def test_refuses_bad_data():
    data = damping_data(np.random.default_rng(0))
    t, x = data.rows[:, 0], data.rows[:, 1] * 1e-3
    with pytest.raises(CalibrationError, match="at least 3 are needed"):
        fit_damping(t[:300], x[:300], 5e-3)  # 0.1 s of free vibration: under 2 cycles
    with pytest.raises(CalibrationError, match="at least 50"):
        fit_damping(t[:20], x[:20], 5e-3)
    backwards = t.copy()
    backwards[100] = backwards[99]
    with pytest.raises(CalibrationError, match="time does not increase at sample 100"):
        fit_damping(backwards, x, 5e-3)
    with pytest.raises(CalibrationError, match="mass = 0 kg is outside the allowed range > 0"):
        fit_damping(t, x, 0.0)
    rng = np.random.default_rng(1)
    with pytest.raises(CalibrationError):
        fit_damping(t, 0.03 + rng.normal(0, 3e-6, t.size), 5e-3)  # no vibration at all

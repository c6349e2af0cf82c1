import numpy as np
import pytest

from calibration import CalibrationError
from calibration.coverage import coverage
from calibration.spring import fit_spring
from sim_bench.calibration_data import spring_data


def fit(data, name="k"):
    t, x_mm, f = data.rows.T
    return fit_spring(x_mm * 1e-3, f, t, name=name)


def test_recovers_stiffness_and_contact_offset_within_uncertainty():
    data = spring_data(np.random.default_rng(11))
    result = fit(data)
    k = result.estimate("k")
    offset = result.estimate("k_contact_offset")
    assert abs(k.value - 62.0) < k.coverage_factor * k.uncertainty
    assert abs(offset.value - data.truth["contact_offset"]) < 3 * offset.uncertainty
    assert result.details["r_squared"] > 0.999


def test_table2_spring_within_2_percent_and_hysteresis_reported():
    result = fit(spring_data(np.random.default_rng(5), stiffness=62.0))
    assert result.headline.value == pytest.approx(62.0, rel=0.02)
    assert result.details["hysteresis_energy_J"] > 0
    assert 0 < result.details["hysteresis_loss_ratio"] < 0.2
    assert result.details["hysteresis_force_N"] == pytest.approx(0.01 * 0.5, rel=0.3)  # 1 % of the peak force
    low, high = result.details["linear_range_m"]
    assert 0.2e-3 <= low < high <= 0.2e-3 + 0.8 * 0.5 / 62.0 + 1e-4  # excludes the toe and the bind


@pytest.mark.parametrize("name,stiffness", [("k1", 27.9e3), ("k2", 53.5e3)])
def test_constraints_and_their_contact_offset(name, stiffness):
    data = spring_data(np.random.default_rng(2), stiffness=stiffness)
    result = fit(data, name)
    assert result.headline.name == name
    assert result.headline.value == pytest.approx(stiffness, rel=0.02)
    offset = result.estimate(f"{name}_contact_offset")
    assert offset.value == pytest.approx(data.truth["contact_offset"], abs=4 * offset.uncertainty)


def test_95_percent_interval_covers_the_truth_90_to_99_percent_of_100_seeds():
    result = coverage("k", range(100))
    assert 90 <= result.hits <= 99
    assert abs(result.z_mean) < 0.3 and 0.85 < result.z_sd < 1.2


def test_loading_only_export_is_fitted():
    rng = np.random.default_rng(3)
    x = np.linspace(0, 6e-3, 200)
    result = fit_spring(x, 62.0 * x + rng.normal(0, 1e-3, x.size))
    assert result.headline.value == pytest.approx(62.0, rel=0.01)
    assert "hysteresis_energy_J" not in result.details


def test_compression_exported_as_negative_values():
    data = spring_data(np.random.default_rng(4))
    t, x_mm, f = data.rows.T
    plain, negated = fit_spring(x_mm * 1e-3, f, t), fit_spring(-x_mm * 1e-3, -f, t)
    assert negated.headline.value == pytest.approx(plain.headline.value)
    assert negated.details["hysteresis_energy_J"] == pytest.approx(plain.details["hysteresis_energy_J"])


def test_refuses_bad_data():
    x = np.linspace(0, 1e-3, 8)
    with pytest.raises(CalibrationError, match="8 force-deflection points, at least 12"):
        fit_spring(x, 62 * x)
    x = np.linspace(0, 5e-3, 100)
    with pytest.raises(CalibrationError, match="not positive"):
        fit_spring(x, -62 * x + np.random.default_rng(0).normal(0, 1e-4, 100))
    with pytest.raises(CalibrationError, match="no linear range"):
        fit_spring(x, np.exp(x / 4e-4) * 1e-3 + np.random.default_rng(0).normal(0, 1e-6, 100))
    with pytest.raises(CalibrationError, match="does not change"):
        fit_spring(np.full(20, 1e-3), np.linspace(0, 1, 20))
    with pytest.raises(CalibrationError, match="must be one of k, k1, k2"):
        fit_spring(x, 62 * x, name="c")


def test_constraint_coverage_and_the_coverage_report(capsys):
    from calibration.coverage import main

    assert 90 <= coverage("k1", range(100)).hits <= 99
    assert main(["mu", "--seeds", "5"]) == 0
    assert "mu" in capsys.readouterr().out

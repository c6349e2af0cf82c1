import numpy as np
import pytest

from calibration import CalibrationError, CalibrationFile
from calibration.coil import drive_from_values, fit_coil, zero_corrected_lift
from calibration.coverage import coverage
from calibration.fits import fit_file
from sim_bench.calibration_data import coil_data
from sim_bench.coil import rl_current


def fit(data, **options):
    p_mm, i, m_g, v = data.rows.T
    return fit_coil(p_mm * 1e-3, i, m_g * 1e-3, voltage=v, **options)


def test_recovers_moment_offset_and_resistance():
    data = coil_data(np.random.default_rng(6))
    result = fit(data, magnet_position=0.032)
    for name, truth in (("coil_moment", 0.24), ("coil_axial_offset", 8e-3), ("coil_resistance", 11.2)):
        estimate = result.estimate(name)
        assert abs(estimate.value - truth) < 4 * estimate.uncertainty, name
    assert result.details["readings_rejected"] == 1  # the misread
    per_amp = result.estimate("coil_force_per_amp")  # what the rig uses, correlation included
    truth = drive_from_values({"coil_moment": 0.24, "coil_axial_offset": 8e-3}).force_per_amp(0.032)
    assert abs(per_amp.value - truth) < 4 * per_amp.uncertainty
    assert per_amp.uncertainty / per_amp.value < result.headline.uncertainty / result.headline.value
    assert result.details["r_squared"] > 0.9999


def test_95_percent_interval_covers_the_truth_90_to_99_percent_of_100_seeds():
    result = coverage("coil_moment", range(100))
    assert 90 <= result.hits <= 99
    assert abs(result.z_mean) < 0.3 and 0.85 < result.z_sd < 1.2


def test_zero_readings_are_interpolated_over_balance_drift():
    current = np.array([0.0, 0.1, 0.2, 0.0, 0.1])
    mass = np.array([10.0, 9.0, 8.0, 10.2, 9.2]) * 1e-3
    lift, weights = zero_corrected_lift(current, mass, 10.0)
    assert lift[[1, 2, 4]] == pytest.approx([10.0 * 1.0667e-3, 10.0 * 2.1333e-3, 10.0 * 1.0e-3], rel=1e-3)
    assert weights.shape == (5, 2)


def test_rig_voltage_gives_the_wanted_mean_force_at_the_capsule():
    data = coil_data(np.random.default_rng(9))
    calibration = CalibrationFile.nominal().with_result(fit(data, magnet_position=0.032))
    drive = calibration.coil()
    period, duty, wanted = 0.030, 0.8, 6.8e-3
    position = calibration.magnet_position(0.04)
    voltage = drive.voltage_for_force(wanted, position, on_time_s=duty * period, period_s=period)
    # drive the coil's RL circuit through 20 periods of the square wave, then average the last on-phase
    on = np.linspace(0.0, duty * period, 4001)
    current = 0.0
    for _ in range(20):
        rise = drive.current(on, voltage, current)
        current = float(rl_current((1 - duty) * period, 0.0, drive.coil_resistance, drive.coil_inductance, rise[-1]))
    assert np.trapezoid(drive.force(position, rise), on) / on[-1] == pytest.approx(wanted, rel=1e-4)
    truth = drive_from_values({"coil_moment": 0.24, "coil_axial_offset": 8e-3})
    assert drive.force(position, 0.3) == pytest.approx(truth.force(position, 0.3), rel=0.005)


def test_resistance_given_or_estimated_when_no_voltage_is_logged():
    data = coil_data(np.random.default_rng(1))
    p_mm, i, m_g, _ = data.rows.T
    given = fit_coil(p_mm * 1e-3, i, m_g * 1e-3, resistance=10.5).estimate("coil_resistance")
    assert given.value == 10.5 and "given" in given.method
    estimated = fit_coil(p_mm * 1e-3, i, m_g * 1e-3).estimate("coil_resistance")
    assert 9 < estimated.value < 13 and "26 AWG" in estimated.method


def test_refuses_bad_data(tmp_path):
    data = coil_data(np.random.default_rng(2))
    p_mm, i, m_g, _ = data.rows.T
    with pytest.raises(CalibrationError, match="no zero reading"):
        fit_coil(p_mm[i > 0] * 1e-3, i[i > 0], m_g[i > 0] * 1e-3)
    two = np.isin(p_mm, [20.0, 25.0])
    with pytest.raises(CalibrationError, match="at 2 coil positions, at least 3"):
        fit_coil(p_mm[two] * 1e-3, i[two], m_g[two] * 1e-3)
    with pytest.raises(CalibrationError, match="3 readings with current, at least 6"):
        fit_coil(np.array([20, 20, 30, 40]) * 1e-3, np.array([0, 0.1, 0.1, 0.1]), np.array([25, 24.9, 24.95, 24.97]) * 1e-3)
    (tmp_path / "heavy.csv").write_text("position_mm,current_A,mass_g\n20,0,25.3\n20,0.1,1e5\n")
    with pytest.raises(CalibrationError, match=r"'mass_g' row 3: value 100000 is not a balance reading \(allowed: >= -10 and <= 10 kg\)"):
        fit_file("coil", tmp_path / "heavy.csv")
    (tmp_path / "miss.csv").write_text("position_mm,mass_g\n20,25.3\n")
    with pytest.raises(CalibrationError, match="column 'current_<unit>' is missing"):
        fit_file("coil", tmp_path / "miss.csv")
    flat = np.where(i > 0, m_g + 0.0, m_g)
    flat[i > 0] = np.repeat(m_g[i == 0], (i > 0).sum() // (i == 0).sum())  # no pull at all
    with pytest.raises(CalibrationError, match="the readings show no coil force"):
        fit_coil(p_mm * 1e-3, i, flat * 1e-3)

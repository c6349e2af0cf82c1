"""Impossible physics is refused wherever it enters: bench data, fitted values, calibration files, the coil drive."""

import json

import numpy as np
import pytest

from calibration import CalibrationError, CalibrationFile, fit_file
from calibration.coil import fit_coil
from rig.cli import main
from rig.ports.coil_calibration import CoilCalibration
from sim_bench.calibration_data import coil_data, generate
from sim_bench.coil import CoilDrive


def negated(path, column):
    """The bench CSV at ``path`` with the values of ``column`` negated, beside it."""
    lines = path.read_text().splitlines()
    header = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    index = lines[header].split(",").index(column)
    out = lines[: header + 1]
    for line in lines[header + 1:]:
        cells = line.split(",")
        cells[index] = repr(-float(cells[index]))
        out.append(",".join(cells))
    target = path.with_name(f"negated-{column}.csv")
    target.write_text("\n".join(out) + "\n")
    return target


@pytest.fixture
def balance(tmp_path):
    return generate("coil", seed=1).write_csv(tmp_path / "balance.csv")


@pytest.mark.parametrize("column", ["voltage_V", "current_A"])
def test_negated_coil_readings_are_refused_naming_column_row_and_range(balance, column):
    with pytest.raises(CalibrationError) as info:
        fit_file("coil", negated(balance, column), magnet_position=0.032)
    message = str(info.value)
    assert f"'{column}'" in message and "row" in message and ">= 0" in message


def test_fitted_coil_values_out_of_their_physical_range_are_refused():
    p_mm, i, m_g, v = coil_data(np.random.default_rng(6)).rows.T
    with pytest.raises(CalibrationError) as info:
        fit_coil(p_mm * 1e-3, i, m_g * 1e-3, voltage=-v, magnet_position=0.032)
    assert "coil_resistance" in str(info.value) and "= -11." in str(info.value) and "> 0" in str(info.value)
    with pytest.raises(CalibrationError) as info:
        fit_coil(p_mm * 1e-3, -i, m_g * 1e-3, magnet_position=0.032)
    assert "coil_moment" in str(info.value) and "> 0" in str(info.value)
    with pytest.raises(CalibrationError) as info:
        fit_coil(p_mm * 1e-3, i, m_g * 1e-3, resistance=-3.0)
    assert "coil_resistance" in str(info.value) and "-3" in str(info.value)
    with pytest.raises(CalibrationError) as info:
        fit_coil(p_mm * 1e-3, i, m_g * 1e-3, magnet_position=float("nan"))
    assert "coil_magnet_position" in str(info.value) and "nan" in str(info.value)


def test_damping_mass_uncertainty_must_be_a_finite_non_negative_number(tmp_path):
    path = generate("damping", seed=1).write_csv(tmp_path / "free.csv")
    with pytest.raises(CalibrationError, match=r"mass_uncertainty.*nan.*>= 0"):
        fit_file("damping", path, mass=5e-3, mass_uncertainty=float("nan"))


def entry(value, unit):
    return {"value": value, "uncertainty": 0.0, "unit": unit, "method": "hand-edited", "date": "2026-01-01T00:00:00Z"}


@pytest.mark.parametrize("name,value,unit,allowed", [
    ("coil_resistance", -11.2, "ohm", "> 0"),
    ("coil_inductance", 0.0, "H", "> 0"),
    ("coil_moment", -0.24, "A m^2", "> 0"),
    ("coil_turns", 0.0, "1", ">= 1"),
    ("amplifier_drop", -2.0, "V", ">= 0"),
    ("coil_force_per_amp", -0.025, "N/A", "> 0"),
    ("coil_magnet_position", 1e6, "m", "<= 1"),
])
def test_hand_edited_file_with_impossible_value_is_refused_naming_field_value_and_range(tmp_path, name, value, unit, allowed):
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({"format": "capsule-rig-calibration", "version": 1, "values": {name: entry(value, unit)}}))
    with pytest.raises(CalibrationError) as info:
        CalibrationFile.load(path)
    message = str(info.value)
    assert name in message and f"{value:g}" in message and allowed in message


def test_coil_drive_with_impossible_values_is_refused_before_any_voltage():
    with pytest.raises(ValueError, match=r"coil_resistance.*-11.2.*> 0"):
        CoilCalibration(CoilDrive(resistance=-11.2), 0.032, 1e-3, 30e-3)
    with pytest.raises(ValueError, match=r"position.*nan"):
        CoilCalibration(CoilDrive(), float("nan"), 1e-3, 30e-3)


class _BrokenDrive(CoilDrive):
    def voltage_for_force(self, *args, **kwargs):
        return -3.155


@pytest.mark.parametrize("force", [float("nan"), float("inf"), -1e-3])
def test_voltage_for_force_refuses_forces_outside_the_range_naming_them(force):
    coil = CoilCalibration(CoilDrive(), 0.032, 1e-3, 30e-3)
    with pytest.raises(ValueError) as info:
        coil.voltage_for_force(force, 0.03, 0.8)
    assert f"{force * 1e3:g} mN" in str(info.value) and ">= 0" in str(info.value)


def test_voltage_for_force_never_returns_a_negative_voltage():
    coil = CoilCalibration(_BrokenDrive(), 0.032, 1e-3, 30e-3)
    with pytest.raises(ValueError) as info:
        coil.voltage_for_force(6.8e-3, 0.03, 0.8)
    assert "6.8 mN" in str(info.value) and "-3.155 V" in str(info.value)


def test_cli_voltage_refuses_a_calibration_file_with_negative_resistance(tmp_path, capsys, balance):
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({"format": "capsule-rig-calibration", "version": 1,
                                "values": {"coil_resistance": entry(-11.2, "ohm")}}))
    code = main(["calibrate", "voltage", str(path), "--force-mN", "6.8", "--period-ms", "30", "--duty", "0.8"])
    error = capsys.readouterr().err
    assert code == 2 and error.count("\n") == 1 and "coil_resistance" in error and "-11.2" in error
    code = main(["calibrate", "coil", str(negated(balance, "voltage_V")), "--out", str(tmp_path / "new.json")])
    error = capsys.readouterr().err
    assert code == 2 and "voltage_V" in error and not (tmp_path / "new.json").exists()


COIL = ["calibrate", "coil", "balance.csv"]
VOLTAGE = ["calibrate", "voltage", "--force-mN", "6.8", "--period-ms", "30", "--duty", "0.8"]


@pytest.mark.parametrize("argv,option,value,allowed", [
    (COIL + ["--magnet-position-mm", "nan"], "--magnet-position-mm", "nan", "-1000"),
    (COIL + ["--magnet-position-mm", "inf"], "--magnet-position-mm", "inf", "1000"),
    (COIL + ["--magnet-position-mm", "5000"], "--magnet-position-mm", "5000", "1000"),
    (COIL + ["--inner-radius-mm", "inf"], "--inner-radius-mm", "inf", "> 0"),
    (COIL + ["--outer-radius-mm", "-3"], "--outer-radius-mm", "-3", "> 0"),
    (COIL + ["--length-mm", "nan"], "--length-mm", "nan", "> 0"),
    (COIL + ["--turns", "-5"], "--turns", "-5", ">= 1"),
    (COIL + ["--turns", "1.5"], "--turns", "1.5", "integer"),
    (COIL + ["--magnet-length-mm", "nan"], "--magnet-length-mm", "nan", ">= 0"),
    (COIL + ["--resistance-ohm", "inf"], "--resistance-ohm", "inf", "> 0"),
    (COIL + ["--inductance-mH", "-1"], "--inductance-mH", "-1", "> 0"),
    (COIL + ["--amplifier-drop-V", "nan"], "--amplifier-drop-V", "nan", ">= 0"),
    (["calibrate", "damping", "free.csv", "--mass-g", "nan"], "--mass-g", "nan", "> 0"),
    (["calibrate", "damping", "free.csv", "--mass-g", "5", "--mass-uncertainty-g", "inf"],
     "--mass-uncertainty-g", "inf", ">= 0"),
    (VOLTAGE + ["--magnet-position-mm", "nan"], "--magnet-position-mm", "nan", "1000"),
    (["calibrate", "voltage", "--force-mN", "inf", "--period-ms", "30", "--duty", "0.8"], "--force-mN", "inf", "> 0"),
    (["calibrate", "voltage", "--force-mN", "6.8", "--period-ms", "nan", "--duty", "0.8"], "--period-ms", "nan", "> 0"),
    (["calibrate", "voltage", "--force-mN", "6.8", "--period-ms", "30", "--duty", "nan"], "--duty", "nan", "< 1"),
])
def test_every_numeric_option_refuses_non_finite_and_out_of_range_values_in_one_line(
        tmp_path, monkeypatch, capsys, argv, option, value, allowed):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    error = capsys.readouterr().err
    assert exit_info.value.code == 2
    assert error.count("\n") == 1 and "Traceback" not in error
    assert f"{option}: {value}" in error and allowed in error
    if value in ("nan", "inf"):
        assert "not a finite number" in error
    assert list(tmp_path.iterdir()) == []

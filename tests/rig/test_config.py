"""The rig configuration: validated, and the calibration file in force drives model and coil."""

import json

import pytest

from rig.assemble import calibration_record, coil_calibration
from rig.config import ConfigError, load_rig_config


def calibration(tmp_path):
    def entry(value, unit):
        return {"value": value, "uncertainty": 0.01 * value, "unit": unit, "method": "test", "date": "2026-12-01T10:00:00Z"}

    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({"format": "capsule-rig-calibration", "version": 1, "values": {
        "k": entry(70.0, "N/m"), "coil_resistance": entry(12.5, "ohm"), "coil_magnet_position": entry(0.035, "m"),
    }}))
    return path


def test_calibration_file_sets_model_and_coil(tmp_path):
    calibration(tmp_path)
    config_path = tmp_path / "rig.toml"
    config_path.write_text('[model]\ncalibration = "calibration.json"\n[coil]\nforce_max_mN = 20\n[limits]\ncurrent_max_A = 1.5\n')
    config = load_rig_config(config_path)
    assert config.model_params().k == 70.0 and config.model_params().mu == 0.2293
    coil = coil_calibration(config)
    assert coil.coil_resistance == 12.5 and coil.position == pytest.approx(0.035)
    assert coil.force_range() == (pytest.approx(1e-3), pytest.approx(20e-3))
    assert config.limits.current_max_A == 1.5
    record = calibration_record(config, coil)
    assert {row["name"] for row in record["values"]} == {"k", "coil_resistance", "coil_magnet_position"}
    explicit = tmp_path / "explicit.toml"
    explicit.write_text('[model]\ncalibration = "calibration.json"\n[coil]\nposition_mm = 42\nresistance_ohm = 11\n')
    coil = coil_calibration(load_rig_config(explicit))
    assert coil.position == pytest.approx(0.042) and coil.coil_resistance == 11


@pytest.mark.parametrize("text, words", [
    ('[pwm]\nkind = "arduino"\nurl = "/dev/x"\n', ["pwm.kind", "arduino"]),
    ('[limits]\nduty_min = 0.9\nduty_max = 0.5\n', ["duty_min"]),
    ('[model]\ncalibration = "missing.json"\n', ["model.calibration", "missing.json"]),
    ('[coil]\nposition_mm = -1\n', ["coil.position_mm", "-1"]),
    ('colour = "red"\n', ["colour"]),
])
def test_bad_configuration_names_the_field(tmp_path, text, words):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as error:
        config = load_rig_config(path)
        coil_calibration(config)
    for word in words:
        assert word in str(error.value)

import json

import pytest
from pydantic import ValidationError

from sim_bench.params import Excitation, ModelParams


def test_defaults_are_table_2():
    p = ModelParams()
    assert (p.m_magnet, p.m_capsule, p.mu) == (1.8e-3, 1.67e-3, 0.2293)
    assert (p.gap1, p.gap2, p.k, p.k1, p.k2, p.c) == (1.6e-3, 0.0, 62.0, 27.9e3, 53.5e3, 0.0156)
    assert p.friction_force == pytest.approx(0.2293 * 3.47e-3 * 9.81)


def test_json_round_trip(tmp_path):
    p = ModelParams(k=70.0, c=0.02)
    p.save(tmp_path / "p.json")
    assert ModelParams.load(tmp_path / "p.json") == p


def test_calibration_file_overrides_named_values(tmp_path):
    cal = {"version": 1, "values": {"k": {"value": 58.0, "uncertainty": 0.4}, "coil_moment": {"value": 1.0}}}
    (tmp_path / "cal.json").write_text(json.dumps(cal))
    p = ModelParams.load(tmp_path / "cal.json")
    assert p.k == 58.0 and p.c == ModelParams().c


def test_unknown_field_is_refused():
    with pytest.raises(ValidationError, match="stiffnes"):
        ModelParams.from_dict({"stiffnes": 1.0})


@pytest.mark.parametrize("duty", [0.0, 1.0, -0.1])
def test_excitation_duty_range(duty):
    with pytest.raises(ValidationError, match="duty"):
        Excitation(period=0.03, duty=duty, force=6.8e-3)

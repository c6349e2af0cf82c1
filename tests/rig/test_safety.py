import pytest

from rig.engine.plan import expand, parse_plan
from rig.engine.safety import PlanRefused, SafetyLimits, check_plan, check_trials, trial_drive


class LinearCoil:
    """Force proportional to voltage: 1 mN per volt, 10 ohm, calibrated 0-20 mN."""

    coil_resistance = 10.0

    def voltage_for_force(self, force, period, duty):
        return force * 1e3

    def force_range(self):
        return (0.0, 20e-3)


def plan(**defaults):
    base = {"duty": 0.5, "force_mN": 6.0, "cycles": 50, "rest_s": 1.0}
    base.update(defaults)
    return expand(parse_plan({"name": "p", "defaults": base, "grid": {"period_ms": [20, 40]}}))


def test_safe_plan_passes_and_drive_is_dv2_over_r():
    trials = plan()
    check_plan(trials, LinearCoil(), SafetyLimits())
    drive = trial_drive(trials[0], LinearCoil(), SafetyLimits())
    assert drive.voltage == pytest.approx(6.0)
    assert drive.current == pytest.approx(0.6)
    assert drive.power == pytest.approx(0.5 * 36 / 10)
    assert drive.heat == pytest.approx(1.8 * 50 * 0.02)
    assert drive.current_limit == pytest.approx(0.72)


def test_every_offending_trial_and_field_is_listed():
    trials = expand(parse_plan({
        "name": "bad",
        "defaults": {"cycles": 10},
        "trials": [
            {"period_ms": 30, "duty": 0.5, "force_mN": 6},
            {"period_ms": 3, "duty": 0.99, "force_mN": 6},
            {"period_ms": 30, "duty": 0.5, "force_mN": 25},
            {"period_ms": 30, "duty": 0.5, "force_mN": 0.3},
        ],
    }))
    with pytest.raises(PlanRefused) as error:
        check_plan(trials, LinearCoil(), SafetyLimits())
    found = {(v.trial, v.field) for v in error.value.violations}
    assert found == {(1, "period_ms"), (1, "duty"), (2, "force_mN"), (3, "voltage_V")}
    text = str(error.value)
    assert "4 limit violation" in text and "period_ms=3" in text and "calibrated range [0, 20] mN" in text


def test_current_and_heat_budgets():
    limits = SafetyLimits(current_max_A=1.0, trial_heat_max_J=5.0, minute_heat_max_J=8.0)
    trials = plan(force_mN=12.0, duty=0.9, cycles=200)
    found = {(v.trial, v.field) for v in check_trials(trials, LinearCoil(), limits)}
    # 12 V / 10 ohm = 1.2 A; heat = 0.9*144/10 * (4 s or 8 s) = 52 J or 104 J
    assert {(0, "current_A"), (1, "current_A"), (0, "heat_J"), (1, "heat_J")} <= found
    assert (1, "heat_per_minute_J") in found


def test_minute_budget_counts_rest_as_cooling():
    limits = SafetyLimits(minute_heat_max_J=20.0)
    coil = LinearCoil()
    # each trial: 0.5*36/10 W = 1.8 W for 5 s = 9 J; back to back three trials = 27 J in a minute
    tight = expand(parse_plan({"name": "p", "defaults": {"duty": 0.5, "force_mN": 6, "duration_s": 5, "repeats": 3}, "trials": [{"period_ms": 50}]}))
    assert any(v.field == "heat_per_minute_J" for v in check_trials(tight, coil, limits))
    rested = expand(parse_plan({"name": "p", "defaults": {"duty": 0.5, "force_mN": 6, "duration_s": 5, "repeats": 3, "rest_s": 30}, "trials": [{"period_ms": 50}]}))
    assert not check_trials(rested, coil, limits)


def test_limits_validate_their_own_order():
    with pytest.raises(ValueError, match="duty_min"):
        SafetyLimits(duty_min=0.9, duty_max=0.5)


def test_a_setting_beyond_the_period_or_duty_limits_is_refused_without_computing_its_drive():
    from rig.assemble import coil_calibration
    from rig.config import RigConfig

    trials = expand(parse_plan({"name": "p", "defaults": {"duty": 1e-300, "force_mN": 6.0, "cycles": 2},
                                "grid": {"period_ms": [1e-300]}}))
    violations = check_trials(trials, coil_calibration(RigConfig()), SafetyLimits())
    assert {v.field for v in violations} == {"period_ms", "duty"}

"""A plan's [control] section: a controlled run as one trial, and its errors naming the field."""

import pytest

from rig.engine.plan import PlanError, envelope, expand, parse_plan

HOLD = {"mode": "velocity", "target_mm_s": 2.5, "duration_s": 8.0, "actuate": "duty", "duty": [0.3, 0.65],
        "period_ms": 36.0, "force_mN": 8.0}


def plan(**control):
    return parse_plan({"name": "c", "control": {**HOLD, **control}})


def test_a_controlled_run_is_one_trial_long_enough_for_its_duration_at_the_top_of_its_box():
    p = plan()
    (trial,) = expand(p)
    assert p.trial_count == 1 and trial.duty == 0.65 and trial.period == pytest.approx(0.036)
    assert trial.duration >= 8.0 and trial.force == pytest.approx(8e-3)
    (worst,) = envelope(p)
    assert worst.duty == 0.65 and worst.force == pytest.approx(1.25 * 8e-3)
    (untrimmed,) = envelope(plan(force_trim_mN=[8.0, 8.0]))
    assert untrimmed == trial


def test_a_period_box_is_checked_at_both_ends():
    p = plan(actuate="period", period_ms=[30.0, 45.0], duty=0.6)
    low, high = envelope(p)
    assert (low.period, high.period) == pytest.approx((0.030, 0.045)) and low.cycles == high.cycles
    assert low.force == high.force == pytest.approx(1.25 * 8e-3)


@pytest.mark.parametrize("change, words", [
    ({"target_mm_s": None}, ["needs target_mm_s"]),
    ({"target_mm": 3.0}, ["target_mm", "not a field of mode = 'velocity'"]),
    ({"duty": 0.5}, ["actuate = 'duty' needs duty as its box"]),
    ({"period_ms": [30.0, 40.0]}, ["period_ms", "only the actuated parameter"]),
    ({"duty": [0.3, 1.2]}, ["1.2", "outside the allowed range", "< 1"]),
    ({"duty": [0.6, 0.4]}, ["not a [min, max] pair"]),
    ({"mode": "position", "target_mm_s": None, "target_mm": 8.0}, ["needs timeout_s"]),
    ({"force_trim_mN": [9.0, 7.0]}, ["force_trim_mN=[9.0, 7.0]", "min <= max"]),
])
def test_a_bad_control_section_names_the_field_the_value_and_what_is_allowed(change, words):
    control = {k: v for k, v in {**HOLD, **change}.items() if v is not None}
    with pytest.raises(PlanError) as error:
        parse_plan({"name": "c", "control": control})
    for word in words:
        assert word in str(error.value), str(error.value)


def test_control_takes_no_grid_and_no_repeats():
    with pytest.raises(PlanError, match="cannot be combined"):
        parse_plan({"name": "c", "control": HOLD, "grid": {"period_ms": [30.0]}})
    with pytest.raises(PlanError, match="remove defaults.repeats"):
        parse_plan({"name": "c", "control": HOLD, "defaults": {"repeats": 2}})

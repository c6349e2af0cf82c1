import json
import math

import pytest

from rig.plan import PlanError, expand, load_plan, parse_plan

DESIGN_EXAMPLE = """
name = "fig15a-short"
[defaults]
duty = 0.8
force_mN = 6.8
cycles = 120          # or duration_s = 4.0
settle_s = 0.5        # excluded from v_avg
repeats = 2
rest_s = 1.0
order = "shuffled"    # or "as-written"
seed = 7
[grid]
period_ms = { start = 25.0, stop = 45.0, step = 5.0 }
[[trials]]
period_ms = 50.0
duty = 0.3
force_mN = 5.8
"""


def test_design_example_loads_and_expands(tmp_path):
    path = tmp_path / "plan.toml"
    path.write_text(DESIGN_EXAMPLE)
    trials = expand(load_plan(path))
    assert len(trials) == 12
    settings = sorted({(round(t.period_ms, 6), t.duty, round(t.force_mN, 6)) for t in trials})
    assert settings == [(25.0, 0.8, 6.8), (30.0, 0.8, 6.8), (35.0, 0.8, 6.8), (40.0, 0.8, 6.8), (45.0, 0.8, 6.8), (50.0, 0.3, 5.8)]
    assert all(t.cycles == 120 and t.settle == 0.5 and t.rest == 1.0 for t in trials)
    assert [t.index for t in trials] == list(range(12))
    assert sorted((t.setting, t.repeat) for t in trials) == [(s, r) for s in range(6) for r in range(2)]
    assert math.isclose(trials[0].period, trials[0].period_ms * 1e-3)


def test_shuffle_is_seeded_and_as_written_keeps_order(tmp_path):
    data = parse_plan({"name": "s", "defaults": {"duty": 0.5, "force_mN": 6, "cycles": 10, "seed": 3, "order": "shuffled"},
                       "grid": {"period_ms": [20, 30, 40, 50]}})
    first = [t.setting for t in expand(data)]
    assert first == [t.setting for t in expand(data)]
    assert sorted(first) == [0, 1, 2, 3]
    written = parse_plan({"name": "s", "defaults": {"duty": 0.5, "force_mN": 6, "cycles": 10},
                          "grid": {"period_ms": [20, 30, 40, 50]}})
    assert [t.setting for t in expand(written)] == [0, 1, 2, 3]


def test_json_plan_with_duration_and_full_grid(tmp_path):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps({"name": "grid", "defaults": {"force_mN": 6.8, "duration_s": 1.0},
                                "grid": {"period_ms": [20, 40], "duty": {"start": 0.2, "stop": 0.6, "step": 0.2}}}))
    trials = expand(load_plan(path))
    assert len(trials) == 6
    assert {t.cycles for t in trials if t.period_ms == 20} == {50}
    assert {t.cycles for t in trials if t.period_ms == 40} == {25}


@pytest.mark.parametrize(
    "data, words",
    [
        ({"name": "x", "grid": {"period_ms": [20]}, "defaults": {"duty": 1.5, "force_mN": 6, "cycles": 3}}, ["defaults.duty", "1.5"]),
        ({"name": "x", "grid": {"period_ms": [20]}, "defaults": {"force_mN": 6, "cycles": 3}}, ["duty is missing"]),
        ({"name": "x", "trials": [{"period_ms": 20, "duty": 0.5, "force_mN": 6}]}, ["trials[0]", "cycles or duration_s"]),
        ({"name": "x", "trials": [{"period_ms": 20, "duty": 0.5, "force_mN": 6, "cycles": 5, "settle_s": 1}]}, ["settle_s=1"]),
        ({"name": "x", "grid": {"period_ms": {"start": 30, "stop": 20, "step": 1}}}, ["grid.period_ms", "stop"]),
        ({"name": "x", "trials": [{"period_ms": -2, "duty": 0.5, "force_mN": 6, "cycles": 1}]}, ["trials.0.period_ms", "-2"]),
        ({"name": "x", "defaults": {"dutty": 0.3}, "trials": []}, ["defaults.dutty"]),
        ({"name": "x"}, ["[grid]"]),
    ],
)
def test_bad_plans_name_the_field(data, words):
    with pytest.raises(PlanError) as error:
        expand(parse_plan(data))
    for word in words:
        assert word in str(error.value)


def test_bad_file(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("name = ")
    with pytest.raises(PlanError, match="not valid TOML"):
        load_plan(path)
    with pytest.raises(PlanError, match="cannot read"):
        load_plan(tmp_path / "missing.toml")

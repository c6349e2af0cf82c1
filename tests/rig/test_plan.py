import json
import math

import pytest

from rig.engine.plan import PlanError, expand, load_plan, parse_plan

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


ADAPTIVE = {"name": "a", "defaults": {"duty": 0.8, "force_mN": 6.8, "duration_s": 1.6, "settle_s": 0.4},
            "adaptive": {"objective": "max_velocity", "period_ms": [20.0, 60.0], "budget": 12}}


def adaptive_plan(adaptive=None, defaults=None, **top):
    return {**ADAPTIVE, "defaults": {**ADAPTIVE["defaults"], **(defaults or {})},
            "adaptive": {**ADAPTIVE["adaptive"], **(adaptive or {})}, **top}


def test_adaptive_plan_counts_its_budget_and_has_no_fixed_trial_list(tmp_path):
    path = tmp_path / "fastest.toml"
    path.write_text('name = "f"\n[defaults]\nduty = 0.8\nforce_mN = 6.8\ncycles = 40\n'
                    '[adaptive]\nobjective = "max_velocity"\nperiod_ms = [20.0, 60.0]\nbudget = 12\nseed = 3\n')
    plan = load_plan(path)
    assert plan.trial_count == 12 and plan.adaptive.free == {"period_ms": (20.0, 60.0)}
    with pytest.raises(PlanError, match="adaptive"):
        expand(plan)


@pytest.mark.parametrize(
    "data, words",
    [
        (adaptive_plan({"period_ms": [60.0, 20.0]}), ["adaptive.period_ms", "min < max"]),
        (adaptive_plan({"duty": [0.0, 0.5]}), ["adaptive.duty", "0.0", "> 0 and < 1"]),
        (adaptive_plan({"force_mN": [1.0, 20_000.0]}), ["adaptive.force_mN", "20000", "<= 10000"]),
        (adaptive_plan({"period_ms": [20.0, 40.0, 60.0]}), ["adaptive.period_ms", "at most 2 items"]),
        (adaptive_plan({"budget": 0}), ["adaptive.budget", "greater than 0"]),
        (adaptive_plan({"budget": 5000}), ["adaptive.budget", "2000"]),
        (adaptive_plan({"objective": "fastest"}), ["adaptive.objective", "max_velocity", "boundary"]),
        (adaptive_plan({"regime": "impacting"}), ["regime", "max_velocity", "max_force_mN"]),
        (adaptive_plan({"objective": "boundary", "duty": [0.2, 0.8]}), ["boundary", "needs regime", "impacting"]),
        (adaptive_plan({"objective": "boundary", "regime": "impacting"}), ["boundary box", "period_ms and duty"]),
        (adaptive_plan({"objective": "boundary", "regime": "impacting", "duty": [0.2, 0.8], "period_columns": 20}),
         ["period_columns=20", "budget=12"]),
        (adaptive_plan({"objective": "boundary", "regime": "impacting", "duty": [0.2, 0.8], "max_force_mN": 9.0}),
         ["max_force_mN", "boundary"]),
        (adaptive_plan({"period_ms": None}), ["box is empty"]),
        (adaptive_plan(defaults={"force_mN": None}), ["force_mN is neither in the box nor in [defaults]"]),
        (adaptive_plan(defaults={"repeats": 2}), ["defaults.repeats=2", "remove repeats"]),
        (adaptive_plan(defaults={"order": "shuffled"}), ["order='shuffled'", "as-written"]),
        (adaptive_plan(defaults={"settle_s": 2.0}), ["period_ms=20", "settle_s=2"]),
        (adaptive_plan(grid={"period_ms": [20.0]}), ["[adaptive]", "[grid] or [[trials]]"]),
        (adaptive_plan(adaptive={"max_force_mN": -1.0}), ["adaptive.max_force_mN", "greater than 0"]),
    ],
)
def test_bad_adaptive_plans_name_the_field(data, words):
    data = {**data, "defaults": {k: v for k, v in data["defaults"].items() if v is not None},
            "adaptive": {k: v for k, v in data["adaptive"].items() if v is not None}}
    with pytest.raises(PlanError) as error:
        parse_plan(data)
    for word in words:
        assert word in str(error.value)

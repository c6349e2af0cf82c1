"""Adaptive plans as procedures: protocol, fastest setting, grazing boundary (synthetic benches)."""

import math

import numpy as np
import pytest

from rig.ports.analysis import Prediction
from rig.engine.plan import envelope, expand, parse_plan, procedure

DEFAULTS = {"duty": 0.8, "force_mN": 6.8, "duration_s": 1.0, "settle_s": 0.2, "rest_s": 0.5}


def fastest_plan(budget=12, seed=0, **box):
    return parse_plan({"name": "fastest", "defaults": DEFAULTS,
                       "adaptive": {"objective": "max_velocity", "budget": budget, "seed": seed, **(box or {"period_ms": [20.0, 60.0]})}})


def boundary_plan(budget=30, **extra):
    return parse_plan({"name": "grazing", "defaults": {"force_mN": 6.8, "duration_s": 1.0, "settle_s": 0.2},
                       "adaptive": {"objective": "boundary", "regime": "impacting", "period_ms": [20.0, 80.0],
                                    "duty": [0.2, 0.8], "budget": budget, **extra}})


def drive(plan, prior, measure):
    """Run the procedure: every trial it yielded and what it returned."""
    steps = procedure(plan, prior)
    trials = []
    try:
        trial = next(steps)
        while True:
            trials.append(trial)
            trial = steps.send(measure(trial))
    except StopIteration as end:
        return trials, end.value


def row(trial, **values):
    return {**trial.to_edge(), "status": "ok", "velocity_uncertainty_mm_s": 0.05, "impacting_measured": None,
            "impacting_confidence": None, "model_impacting": None, **values}


def bump(period_ms, peak_ms, height=5.0, width=6.0):
    return height * math.exp(-0.5 * ((period_ms - peak_ms) / width) ** 2)


def test_grid_procedure_yields_its_expansion_and_returns_nothing():
    plan = parse_plan({"name": "g", "defaults": DEFAULTS, "grid": {"period_ms": [20, 30, 40]}})
    trials, outcome = drive(plan, lambda *_: pytest.fail("a grid needs no prior"), lambda t: row(t, velocity_mm_s=1.0))
    assert trials == expand(plan) == envelope(plan)
    assert outcome == {}


def test_optimum_found_despite_a_misleading_prior():
    rng = np.random.default_rng(4)
    prior = lambda period, duty, force: Prediction(bump(period * 1e3, 30.0) * 1e-3, 5e-3, False)
    measure = lambda t: row(t, velocity_mm_s=bump(t.period_ms, 47.0, height=4.0) + rng.normal(0, 0.1))
    trials, outcome = drive(fastest_plan(budget=14), prior, measure)
    assert 1 <= len(trials) <= 14
    assert [t.index for t in trials] == list(range(len(trials)))
    assert all(20.0 <= t.period_ms <= 60.0 and t.duty == 0.8 and math.isclose(t.force_mN, 6.8) for t in trials)
    optimum = outcome["optimum"]
    assert abs(optimum["period_ms"] - 47.0) <= 3.0
    assert optimum["velocity_mm_s"] > 0.9 * 4.0 and optimum["velocity_uncertainty_mm_s"] > 0
    assert {"period_ms", "duty", "force_mN", "velocity_mm_s", "velocity_uncertainty_mm_s"} <= optimum.keys()


def test_repeats_share_their_setting():
    rng = np.random.default_rng(1)
    prior = lambda period, duty, force: Prediction(bump(period * 1e3, 40.0) * 1e-3, 5e-3, False)
    trials, _ = drive(fastest_plan(budget=8), prior, lambda t: row(t, velocity_mm_s=bump(t.period_ms, 40.0) + rng.normal(0, 0.5)))
    by_point = {}
    for t in trials:
        by_point.setdefault((t.period, t.duty, t.force), set()).add(t.setting)
    assert all(len(settings) == 1 for settings in by_point.values())
    assert len({s for settings in by_point.values() for s in settings}) == len(by_point)
    for setting in {t.setting for t in trials}:
        assert [t.repeat for t in trials if t.setting == setting] == list(range(sum(t.setting == setting for t in trials)))


def test_two_parameter_box_and_force_limit_are_respected():
    def prior(period, duty, force):
        return Prediction(bump(period * 1e3, 30.0) * duty * 1e-3, (20e-3 if duty > 0.6 else 5e-3), False)

    plan = parse_plan({"name": "f", "defaults": DEFAULTS,
                       "adaptive": {"objective": "max_velocity", "period_ms": [20.0, 60.0], "duty": [0.2, 0.9],
                                    "budget": 8, "seed": 2, "max_force_mN": 10.0}})
    trials, outcome = drive(plan, prior, lambda t: row(t, velocity_mm_s=bump(t.period_ms, 30.0) * t.duty))
    assert len(trials) <= 8
    assert all(20.0 <= t.period_ms <= 60.0 and 0.2 <= t.duty <= 0.6 for t in trials)
    assert outcome["optimum"]["duty"] <= 0.6


def test_failed_trials_count_against_the_budget():
    prior = lambda period, duty, force: Prediction(1e-3, 5e-3, False)
    trials, outcome = drive(fastest_plan(budget=5), prior, lambda t: row(t, status="failed", velocity_mm_s=None))
    assert len(trials) == 5
    assert outcome == {"optimum": None}


def test_search_stops_early_once_the_optimum_is_tight():
    prior = lambda period, duty, force: Prediction(bump(period * 1e3, 40.0, width=30.0) * 1e-3, 5e-3, False)
    plan = parse_plan({"name": "t", "defaults": DEFAULTS, "adaptive": {
        "objective": "max_velocity", "period_ms": [20.0, 60.0], "budget": 40, "relative_tolerance": 0.3}})
    trials, outcome = drive(plan, prior, lambda t: row(t, velocity_mm_s=bump(t.period_ms, 40.0, width=30.0)))
    assert len(trials) < 40 and outcome["optimum"]["stopped"] == "interval"


def true_boundary(period_ms):
    return 0.35 + 0.006 * (period_ms - 20.0)


def test_boundary_bisects_to_the_tolerance_from_a_shifted_prior():
    prior = lambda period, duty, force: Prediction(0.0, 5e-3, duty < true_boundary(period * 1e3) - 0.12)
    measure = lambda t: row(t, impacting_measured=t.duty < true_boundary(t.period_ms), impacting_confidence=0.9)
    trials, outcome = drive(boundary_plan(budget=30, period_columns=5), prior, measure)
    assert len(trials) <= 30
    assert all(20.0 <= t.period_ms <= 80.0 and 0.2 <= t.duty <= 0.8 for t in trials)
    found = outcome["boundary"]
    assert [p["period_ms"] for p in found] == pytest.approx([20.0, 35.0, 50.0, 65.0, 80.0])
    for point in found:
        assert abs(point["duty"] - true_boundary(point["period_ms"])) <= 0.02 + 1e-9
        low, high = point["duty_bracket"]
        assert low < true_boundary(point["period_ms"]) <= high and point["model_labels"] == 0


def test_boundary_outside_the_box_and_model_labels_are_reported():
    prior = lambda period, duty, force: Prediction(0.0, 5e-3, True)
    trials, outcome = drive(boundary_plan(budget=6, period_columns=3), prior, lambda t: row(t, model_impacting=True))
    assert len(trials) == 3
    assert all(t.duty == 0.8 for t in trials)
    assert [(p["duty"], p["regime"], p["model_labels"]) for p in outcome["boundary"]] == [(None, "impacting", 1)] * 3


def test_boundary_budget_is_shared_across_columns():
    prior = lambda period, duty, force: Prediction(0.0, 5e-3, duty < 0.5)
    trials, outcome = drive(boundary_plan(budget=7, period_columns=7, duty_tolerance=0.001), prior,
                            lambda t: row(t, impacting_measured=t.duty < 0.3))
    assert len(trials) == 7
    assert len(outcome["boundary"]) == 7 and all(p["trials"] == 1 for p in outcome["boundary"])


def test_envelope_checks_every_corner_then_the_budget_at_the_worst():
    plan = fastest_plan(budget=5, period_ms=[20.0, 60.0], duty=[0.3, 0.7], force_mN=[4.0, 8.0])
    trials = envelope(plan)
    assert plan.trial_count == 5 and len(trials) == 8 + 5
    corners = {(round(t.period_ms, 6), t.duty, round(t.force_mN, 6)) for t in trials[:8]}
    assert corners == {(p, d, f) for p in (20.0, 60.0) for d in (0.3, 0.7) for f in (4.0, 8.0)}
    worst = trials[8:]
    assert all(t.duty == 0.7 and math.isclose(t.force_mN, 8.0) for t in worst)
    assert max(t.duration for t in trials) == worst[0].duration
    assert [t.index for t in trials] == list(range(13)) and [t.repeat for t in worst] == [1, 2, 3, 4, 5]


def cliff(period_ms, edge_ms):
    """A model-like V_avg [mm/s]: nothing below the cliff at ``edge_ms``, 5 mm/s at it, falling after."""
    return 0.0 if period_ms < edge_ms else 5.0 - 0.1 * (period_ms - edge_ms)


def test_a_cliff_the_model_puts_too_late_is_looked_behind_without_repeating_its_edge():
    prior = lambda period, duty, force: Prediction(cliff(period * 1e3, 30.0) * 1e-3, 5e-3, False)
    trials, outcome = drive(fastest_plan(budget=12), prior, lambda t: row(t, velocity_mm_s=cliff(t.period_ms, 27.0)))
    assert cliff(outcome["optimum"]["period_ms"], 27.0) >= 0.97 * 5.0
    assert any(t.period_ms < 29.0 for t in trials)
    assert max(sum(t.setting == s for t in trials) for s in {t.setting for t in trials}) <= 2


def test_the_last_trial_repeats_an_incumbent_measured_once():
    prior = lambda period, duty, force: Prediction(bump(period * 1e3, 35.0) * 1e-3, 5e-3, False)
    trials, outcome = drive(fastest_plan(budget=6), prior, lambda t: row(t, velocity_mm_s=bump(t.period_ms, 45.0)))
    optimum = outcome["optimum"]
    assert optimum["trials"] == 2 and trials[-1].period_ms == pytest.approx(optimum["period_ms"])
    assert len({t.setting for t in trials}) == 5


def test_displaced_model_errors_follow_the_models_steps():
    from rig.adaptive.velocity_search import DisplacedModel, displacements

    step = np.where(np.linspace(0.0, 1.0, 81) < 0.5, 0.0, 1.0)
    errors = displacements(step, 81, 1, 0.1)
    assert errors.shape == (81, 17)
    assert np.all(errors[:30] == 0.0) and np.all(errors[51:] == 0.0)
    assert np.max(np.abs(errors[39:41])) == 1.0
    kernel = DisplacedModel(errors, 81, 0.1)
    units = np.linspace(0.0, 1.0, 81)[:, None]
    covariance = kernel(units)
    assert np.allclose(np.diag(covariance), kernel.diag(units)) and np.min(np.linalg.eigvalsh(covariance)) > -1e-12
    below, above = 39, 41
    correlation = covariance[below, above] / np.sqrt(covariance[below, below] * covariance[above, above])
    assert correlation < 0.5


def test_scatter_comes_from_repeats_pooled_with_its_prior():
    from rig.adaptive.velocity_search import SCATTER, SCATTER_WEIGHT, ResidualSurrogate, pooled_scatter

    units = np.linspace(0.0, 1.0, 81)[:, None]
    distinct = units[[10, 30, 50, 70]]
    assert pooled_scatter(distinct, np.array([0.1, -0.2, 0.3, 0.0]), np.zeros(4)) == SCATTER
    repeated = units[[10, 10, 10, 30, 30, 50]]
    values = np.array([0.1, 0.2, 0.3, -0.2, -0.1, 0.3])
    spread = 0.02 + 0.005
    assert pooled_scatter(repeated, values, np.zeros(6)) == pytest.approx((SCATTER_WEIGHT * SCATTER + spread) / (SCATTER_WEIGHT + 3))
    assert pooled_scatter(repeated, values, np.full(6, 0.01)) == pytest.approx(
        (SCATTER_WEIGHT * SCATTER + spread - 3 * 0.01) / (SCATTER_WEIGHT + 3))
    surrogate = ResidualSurrogate(1, 1e-3, 0, np.zeros((81, 3)))
    surrogate.fit(repeated, values * 1e-3, np.zeros(6))
    assert surrogate.noise == pytest.approx(pooled_scatter(repeated, values, np.zeros(6)) * 1e-6)

"""Identification on synthetic histories of the exact model: recovery, what cannot be told,
per-trial parameters, fixed parameters' uncertainty, the predictability horizon, the CLI's
JSON, --save and its error messages."""

import json
from dataclasses import replace

import numpy as np
import pytest

from calibration.file import CalibrationFile
from rig.cli import main
from rig.identification import fit
from rig.identification.fit import (Horizon, IdentificationError, Problem, check_free, common_costs, global_search,
                                    identify_parameters, trial_horizon, within)
from rig.identification.data import TrialHistory
from rig.identification.identified import identify
from rig.identification.inline_executor import InlineExecutor
from rig.data.recording import CampaignRecorder
from rig.data.store import RunStore, new_campaign_id
from sim_bench.model.window import capsule_positions
from sim_bench.params import Excitation, ModelParams

TRUTH = ModelParams(k=74.4, mu=0.21)
PERIODS_MS = (25.0, 35.0, 50.0)
DURATION_S = 0.8
FPS = 30.0
SIGMA_M = 2e-5


def _trials(params=TRUTH, seed=1, repeats=2, mus=None):
    """Histories at PERIODS_MS, ``repeats`` each; ``mus``: each trial's own mu (else ``params.mu``)."""
    rng = np.random.default_rng(seed)
    out = []
    for setting, period_ms in enumerate(PERIODS_MS):
        for _ in range(repeats):
            excitation = Excitation(period=period_ms * 1e-3, duty=0.8, force=7.2e-3, time_constant=1.27e-3)
            t = np.arange(0.01, DURATION_S, 1 / FPS)
            trial_params = params if mus is None else params.model_copy(update={"mu": mus[len(out)]})
            x = capsule_positions(trial_params, excitation, t) + rng.normal(0, SIGMA_M, t.size)
            window = (0.2, float(t[-1]))
            v = float(np.diff(capsule_positions(trial_params, excitation, np.array(window)))[0] / (window[1] - window[0]))
            out.append(TrialHistory("synthetic", len(out), (period_ms, 0.8, 6.8), excitation, t, x, np.full(t.size, SIGMA_M),
                                    window, v, 1e-5))
    return out


def test_k_and_mu_are_recovered_within_their_intervals():
    trials = _trials()
    result = identify(trials, ModelParams(), ["k", "mu"], InlineExecutor(), friction="coulomb", bootstrap=0, folds=3)
    document = result.to_json()
    for name, truth in (("k", 74.4), ("mu", 0.21)):
        entry = document["parameters"][name]
        assert entry["value"] == pytest.approx(truth, rel=0.01)
        low, high = entry["interval95"]
        assert low <= truth <= high
    assert document["converged"] is True
    assert document["heldout_rms_mm_s"] < document["heldout_rms_before_mm_s"]
    assert document["rms_mm"] < 2 * SIGMA_M * 1e3


def test_a_parameter_the_data_cannot_tell_is_reported_without_a_number():
    problem = Problem(tuple(_trials(repeats=1)), ModelParams(), ("mu", "g"))
    estimate = identify_parameters(problem, InlineExecutor(), points=8, rounds=2, keep=1)
    assert estimate.identifiable == {"mu": False, "g": False}
    assert "separately from g" in estimate.reasons["mu"]


def test_a_per_trial_friction_is_fitted_trial_by_trial_and_reported_as_its_mean_and_spread():
    mus = TRUTH.mu * (1 + 0.03 * np.random.default_rng(4).standard_normal(2 * len(PERIODS_MS)))
    trials = _trials(seed=4, mus=mus)
    c_uncertainty = 0.03 * ModelParams().c
    result = identify(trials, ModelParams(), ["k", "mu"], InlineExecutor(), friction="coulomb", bootstrap=0, folds=0,
                      per_trial=["mu"], uncertainties={"c": c_uncertainty, "k": 1.0})
    document = result.to_json()
    k, mu = document["parameters"]["k"], document["parameters"]["mu"]
    assert k["interval95"][0] <= TRUTH.k <= k["interval95"][1] and k["value"] == pytest.approx(TRUTH.k, rel=0.03)
    assert mu["per_trial"] is True and mu["value"] == pytest.approx(mus.mean(), rel=0.01)
    assert mu["interval95"][0] <= mus.mean() <= mu["interval95"][1]
    assert mu["spread"] == pytest.approx(np.std(result.estimate.trial_values()["mu"], ddof=1))
    assert 0.5 < mu["spread"] / mus.std(ddof=1) < 2.0
    assert mu["uncertainty"] >= mus.std(ddof=1) / np.sqrt(len(trials)) * 0.9
    assert set(k["uncertainty_budget"]) == {"fit", "c"} and k["uncertainty_budget"]["c"] > 0
    assert k["uncertainty"] ** 2 == pytest.approx(k["uncertainty_budget"]["fit"] ** 2 + k["uncertainty_budget"]["c"] ** 2)
    assert document["chi2_per_dof"] < 1.5


def test_a_chaotic_trial_is_fitted_only_up_to_its_horizon_and_a_regular_one_whole():
    t = np.arange(0.0, 1.6, 1 / 60) + 1 / 120
    values = np.array([TRUTH.k, TRUTH.mu])
    problem = Problem(tuple(_trials(repeats=1)), ModelParams(), ("k", "mu"))
    kept = {}
    for period_ms in (25.0, 35.0):
        excitation = Excitation(period=period_ms * 1e-3, duty=0.8, force=7.1e-3, time_constant=1.27e-3)
        x = capsule_positions(TRUTH, excitation, t)
        trial = TrialHistory("synthetic", 0, (period_ms, 0.8, 7.1), excitation, t, x, np.full(t.size, SIGMA_M),
                             (0.4, float(t[-1])), 0.0, 1e-5)
        kept[period_ms] = trial_horizon(problem, values, trial)
    assert 3 <= kept[25.0].kept < t.size and kept[25.0].time == pytest.approx(t[kept[25.0].kept])
    assert kept[35.0].kept == t.size and kept[35.0].time is None and not kept[35.0].left_out


def test_candidates_are_compared_on_the_residuals_all_of_them_predict(monkeypatch):
    """A candidate whose own horizon leaves out the frames it gets wrong looks better by χ²
    within its own horizon; over the frames both predict the better fit wins."""
    trials = _trials(repeats=1)
    spoilt = trials[0]
    x = spoilt.x.copy()
    x[4:] += 10 * SIGMA_M * np.random.default_rng(2).standard_normal(x.size - 4)
    trials[0] = type(spoilt)(**{**spoilt.__dict__, "x": x})
    problem = Problem(tuple(trials), ModelParams(), ("k", "mu"))
    right = np.array([TRUTH.k, TRUTH.mu]) / problem.scales()
    off = right * np.array([1.01, 1.0])
    whole = tuple(Horizon("synthetic", t.trial, t.times.size, t.times.size, None) for t in trials)
    short = (replace(whole[0], kept=4, time=float(trials[0].times[4])), *whole[1:])
    monkeypatch.setattr(fit, "horizons", lambda full, scaled, executor: whole if scaled[0] == right[0] else short)
    own = [float(np.sum(within(problem, h).residuals(c) ** 2)) for c, h in ((right, whole), (off, short))]
    assert own[1] < own[0]
    costs, common = common_costs(problem, [right, off], InlineExecutor())
    assert costs[0] < costs[1] and [h.kept for h in common] == [h.kept for h in short]


def test_the_search_keeps_the_best_point_of_each_basin():
    """On a cost with two basins the search narrows round both and returns the deeper first."""
    class TwoBasins(Problem):
        def residuals(self, scaled):
            u = np.log(np.asarray(scaled, dtype=float)[0])
            return np.array([min((u - 0.3) ** 2 + 1e-4, (u + 0.3) ** 2) * 100.0])

    problem = TwoBasins(tuple(_trials(repeats=1)), ModelParams(), ("k",))
    starts = global_search(problem, InlineExecutor(), points=16, rounds=4, seed=3, spread=2.0, keep=2)
    assert len(starts) == 2
    assert np.log(starts[0][0]) == pytest.approx(-0.3, abs=0.02) and np.log(starts[1][0]) == pytest.approx(0.3, abs=0.02)


@pytest.mark.parametrize("names, friction, per_trial, words", [
    (["stiffness"], "coulomb", [], ["'stiffness'", "allowed:", "k,"]),
    (["friction_gain"], "coulomb", [], ["'friction_gain'", "velocity law", "--friction velocity"]),
    (["k"], "viscous", [], ["--friction", "'viscous'", "coulomb, velocity"]),
    (["k", "k"], "coulomb", [], ["k named more than once"]),
    (["k"], "coulomb", ["mu"], ["--per-trial", "'mu' is not free", "(k)"]),
    (["k", "mu"], "coulomb", ["mu", "mu"], ["--per-trial", "mu named more than once"]),
])
def test_a_bad_request_names_the_field_the_value_and_what_is_allowed(names, friction, per_trial, words):
    with pytest.raises(IdentificationError) as caught:
        check_free(names, friction, per_trial)
    assert all(word in str(caught.value) for word in words)


def _recorded_campaign(root, trials) -> str:
    store = RunStore(root)
    campaign = new_campaign_id("synthetic")
    store.create_campaign(campaign, "synthetic", "sim", {}, len(trials))
    row = store.campaign(campaign)
    recorder = CampaignRecorder(row.mcap_path)
    for trial in trials:
        e = trial.excitation
        for t, x in zip(trial.times, trial.x):
            recorder.write("/tracking/capsule", {"trial": trial.trial, "t_s": float(t), "x_mm": float(x * 1e3), "y_mm": 0.0,
                                                 "confidence": 1.0, "uncertainty_mm": SIGMA_M * 1e3, "lost": False})
        store.record_trial(campaign, {
            "trial": trial.trial, "setting": PERIODS_MS.index(trial.setting[0]), "repeat": 0, "period_ms": trial.setting[0],
            "duty": e.duty, "force_mN": 6.8, "actual_period_ms": e.period * 1e3, "actual_duty": e.duty,
            "delivered_force_mN": e.force * 1e3, "coil_time_constant_ms": e.time_constant * 1e3,
            "velocity_mm_s": trial.velocity * 1e3, "velocity_uncertainty_mm_s": 0.01,
            "window_start_s": trial.window[0], "window_end_s": trial.window[1], "status": "ok"})
    recorder.close()
    return campaign


def test_identify_json_and_save_round_trip(tmp_path, capsys):
    data = tmp_path / "runs"
    campaign = _recorded_campaign(data, _trials(params=ModelParams(k=74.4), repeats=1))
    saved = tmp_path / "calibration.json"
    code = main(["identify", campaign, "--free", "k", "--friction", "coulomb", "--data", str(data), "--workers", "1",
                 "--bootstrap", "0", "--folds", "0", "--save", str(saved), "--json"])
    assert code == 0
    document = json.loads(capsys.readouterr().out)
    assert set(document) >= {"parameters", "correlation", "friction_law", "information_criteria", "rms_mm",
                             "heldout_rms_mm_s", "converged", "campaigns"}
    k = document["parameters"]["k"]
    assert set(k) >= {"value", "uncertainty", "unit"} and k["unit"] == "N/m"
    assert k["value"] == pytest.approx(74.4, rel=0.01)
    assert document["campaigns"] == [campaign] and document["friction_law"] == "coulomb"
    calibration = CalibrationFile.load(saved)
    assert calibration.identified.campaigns == [campaign] and calibration.identified.software_version
    assert calibration.model_params().k == pytest.approx(k["value"])
    assert ModelParams.load(saved).k == pytest.approx(k["value"])


def test_identify_refuses_an_unknown_parameter_by_name(tmp_path, capsys):
    assert main(["identify", "any", "--free", "k,spring", "--data", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert "'spring' is not a parameter" in error and "allowed:" in error and "force_scale" in error

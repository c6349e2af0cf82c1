"""The twin with its deliberate deviations off (the coil's RL rise kept) agrees with the model
within the measurement's uncertainty; the same twin with a spring stiffer than the
calibration says is found out. Real firmware and drivers on ptys, real MCAP, real CLI."""

import json

import pytest

from rig.campaign import open_session
from rig.cli import main
from rig.config import load_rig_config
from rig.engine.plan import parse_plan

PLAN = {
    "name": "like-with-like",
    "defaults": {"duty": 0.8, "force_mN": 6.8, "duration_s": 1.6, "settle_s": 0.4, "repeats": 2, "rest_s": 0.0},
    "grid": {"period_ms": [30.0, 40.0, 50.0]},
}
IDEAL = 'friction = "coulomb", falloff = "none", scatter = 0.0, trial_scatter = 0.0'


def _compare(tmp_path, capsys, world: str, repeats: int = 2) -> dict:
    tmp_path.mkdir(parents=True)
    config_path = tmp_path / "twin.toml"
    config_path.write_text(f"[twin]\nworld = {{ {world} }}\n", encoding="utf-8")
    data = tmp_path / "data"
    with open_session("sim", load_rig_config(config_path), data) as session:
        status = session.engine.run(parse_plan({**PLAN, "defaults": {**PLAN["defaults"], "repeats": repeats}}))
    assert status.state == "completed", status.message
    capsys.readouterr()
    assert main(["runs", "compare", status.campaign_id, "--out", str(data), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
def test_the_ideal_twin_agrees_with_the_model_and_a_stiffer_spring_does_not(tmp_path, capsys):
    ideal = _compare(tmp_path / "ideal", capsys, IDEAL)
    assert ideal["agree"] is True and ideal["dof"] == 3
    for setting in ideal["settings"]:
        assert setting["n"] == 2
        assert setting["model_mm_s"] == pytest.approx(setting["measured_mean_mm_s"], rel=0.03)
        assert abs(setting["z"]) <= 3
        assert setting["delivered_force_mN"] > 6.8
        low, high = setting["model_band95_mm_s"]
        assert low <= setting["model_mm_s"] <= high
    stiff = _compare(tmp_path / "stiff", capsys, IDEAL + ", params = { k = 74.4 }", repeats=1)
    assert stiff["agree"] is False and stiff["chi2_per_dof"] > 10

"""``calibrate friction --acquire``: tilt trials typed at the prompt (``input()`` answered by the test)."""

import json
import re

from rig.cli import main


def data_rows(path):
    """The data rows of a bench CSV (no notes, no header)."""
    return [line for line in path.read_text().splitlines() if line and not line.startswith("#")][1:]


def test_friction_trials_are_validated_and_stop_once_the_interval_is_tight(tmp_path, monkeypatch, capsys):
    answers = iter(["abc", "95", "12.9", "12.95", "-3", "12.85", "12.9", "12.92", "12.88", "12.91", "12.9"])
    monkeypatch.setattr("builtins.input", lambda prompt: next(answers))
    csv_path = tmp_path / "tilt.csv"
    assert main(["calibrate", "friction", "--acquire", str(csv_path), "--tolerance", "0.002", "--json"]) == 0
    out = capsys.readouterr().out
    assert "refused: angle_deg='abc' is not a number" in out
    assert "refused: angle_deg=95 is outside the allowed range 0 < angle < 90 deg" in out
    assert "refused: angle_deg=-3 must be > 0" in out
    assert re.search(r"within the tolerance ±0.002, enough trials", out)
    trials = len(data_rows(csv_path))
    assert 5 <= trials <= 8
    assert json.loads(out.splitlines()[-1])["name"] == "mu"


def test_friction_resume_keeps_the_form_and_numbers_on(tmp_path, monkeypatch, capsys):
    csv_path = tmp_path / "tilt.csv"
    answers = iter(["70", "300", "q"])
    monkeypatch.setattr("builtins.input", lambda prompt: next(answers))
    assert main(["calibrate", "friction", "--acquire", str(csv_path), "--form", "base"]) == 2  # one trial: no fit
    answers = iter(["69", "300", "71", "300", "70.5", "300", "q"])
    monkeypatch.setattr("builtins.input", lambda prompt: next(answers))
    assert main(["calibrate", "friction", "--resume", str(csv_path), "--max-trials", "10"]) == 0
    assert data_rows(csv_path) == ["1,70,300", "2,69,300", "3,71,300", "4,70.5,300"]
    assert "stopped by the operator after 4 trials" in capsys.readouterr().out

"""``calibrate coil --acquire`` end to end on the simulated supply and balance over real ptys.

The operator is ``input()`` answered by the test, acting on the simulated set-up as the
operator's hands would (moving the coil, swapping its leads).
"""

import json
import os
import re
import signal
import threading
import time

import pytest

from calibration import CalibrationFile
from rig.acquire.coil import HEADER, CoilPlan, CoilPlanError, coil_steps
from rig.acquire.data_log import DataLog, DataLogError
from rig.cli import main
from sim_bench.devices.coil_on_balance import TWIN_AXIAL_OFFSET, SimulatedCoilCalibrationBench

POSITIONS = "2:29:9"
POSITIONS_M = (2e-3, 11e-3, 20e-3, 29e-3)
TWIN_MOMENT = 0.24


class CoilOperator:
    """Answers the coil acquisition's prompts by moving the simulated coil and swapping its leads."""

    def __init__(self, bench):
        self.bench = bench
        self.prompts = []

    def __call__(self, prompt: str) -> str:
        self.prompts.append(prompt)
        if match := re.search(r"move the coil to ([-\d.]+) mm", prompt):
            self.bench.setup.position_m = float(match[1]) * 1e-3
        if "swapped (-)" in prompt:
            self.bench.setup.leads_swapped = True
        elif "as wired (+)" in prompt:
            self.bench.setup.leads_swapped = False
        return ""


@pytest.fixture
def bench():
    with SimulatedCoilCalibrationBench(settling_s=0.01, seed=5) as simulated:
        yield simulated


def coil_command(bench, *extra):
    return ["calibrate", "coil", "--acquire", "--balance", bench.balance_path, "--supply", bench.supply_path,
            "--positions", POSITIONS, "--currents", "0.5", *extra]


def data_rows(path):
    """The data rows of a bench CSV (no notes, no header)."""
    return [line for line in path.read_text().splitlines() if line and not line.startswith("#")][1:]


def output_on_spans(supply):
    """(on, off) host times of every period the supply output was on."""
    spans, on = [], None
    for state in supply.history():
        if state.output_on and on is None:
            on = state.t_s
        elif not state.output_on and on is not None:
            spans.append((on, state.t_s))
            on = None
    assert on is None, "the supply output was left on"
    return spans


def test_coil_acquisition_recovers_the_twins_moment_and_merges_it(bench, tmp_path, monkeypatch, capsys):
    operator = CoilOperator(bench)
    monkeypatch.setattr("builtins.input", operator)
    csv_path, calibration = tmp_path / "balance.csv", tmp_path / "calibration.json"
    status = main(coil_command(bench, str(csv_path), "--magnet-position-mm", "32", "--out", str(calibration),
                               "--json"))
    assert status == 0, capsys.readouterr().err
    result = json.loads(capsys.readouterr().out.splitlines()[-1])
    low, high = result["interval95"]
    assert result["name"] == "coil_moment" and low <= TWIN_MOMENT <= high
    offset = CalibrationFile.load(calibration).values["coil_axial_offset"]
    assert abs(offset.value - TWIN_AXIAL_OFFSET) <= 3 * offset.uncertainty     # the balance drifts with wall time: the data vary with the pace
    plan = CoilPlan(POSITIONS_M, (0.5,))
    assert len(data_rows(csv_path)) == len(coil_steps(plan))
    assert sum("set the coil leads" in p for p in operator.prompts) == 4   # one lead swap per position
    assert len(output_on_spans(bench.supply)) == 8                  # on only for the loaded readings


def test_ctrl_c_leaves_the_supply_off_and_the_rows_then_resume_completes(bench, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("builtins.input", CoilOperator(bench))
    csv_path = tmp_path / "balance.csv"

    def press_ctrl_c_while_energised():
        while len([s for s in bench.supply.history() if s.output_on]) < 3:
            time.sleep(0.005)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=press_ctrl_c_while_energised, daemon=True).start()
    assert main(coil_command(bench, str(csv_path))) == 130
    err = capsys.readouterr().err
    assert "interrupted; supply output off" in err and f"--resume {csv_path}" in err
    assert not bench.supply.state.output_on
    rows_before = data_rows(csv_path)
    assert 4 <= len(rows_before) <= 7

    assert main(["calibrate", "coil", "--acquire", "--resume", str(csv_path), "--balance", bench.balance_path,
                 "--supply", bench.supply_path, "--json"]) == 0, capsys.readouterr().err
    result = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert result["interval95"][0] <= TWIN_MOMENT <= result["interval95"][1]
    rows = data_rows(csv_path)
    assert rows[:len(rows_before)] == rows_before
    plan = coil_steps(CoilPlan(POSITIONS_M, (0.5,)))
    steps = [row.rsplit(",", 1)[1] for row in rows]
    assert [int(s) for s in steps if s.isdigit()] == list(range(len(plan)))
    assert steps.count("resume") == (1 if plan[len(rows_before)].current_A else 0)
    output_on_spans(bench.supply)


def test_a_vanished_balance_stops_the_acquisition_with_the_supply_off(bench, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("builtins.input", CoilOperator(bench))
    bench.balance.faults.vanish_after_replies = 2   # '@' and the first zero; gone during the first loaded reading
    assert main(coil_command(bench, str(tmp_path / "balance.csv"))) == 2
    err = capsys.readouterr().err
    assert bench.balance_path in err and "supply output off" in err and "--resume" in err
    assert not bench.supply.state.output_on
    output_on_spans(bench.supply)


def test_a_vanished_supply_is_reported_as_not_switched_off(bench, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("builtins.input", CoilOperator(bench))

    def unplug_while_energised():
        while not bench.supply.state.output_on:
            time.sleep(0.002)
        bench.supply.port.close()

    threading.Thread(target=unplug_while_energised, daemon=True).start()
    assert main(coil_command(bench, str(tmp_path / "balance.csv"))) == 2
    err = capsys.readouterr().err
    assert "the supply did not confirm its output off" in err and "switch it off by hand" in err
    assert "; supply output off" not in err


def test_plan_values_out_of_range_are_refused_naming_field_value_and_range(bench, tmp_path, capsys):
    assert main(coil_command(bench, str(tmp_path / "a.csv"), "--currents", "6")) == 2
    assert "currents_A: 6 A is outside the allowed range 0 < I <= 5 A" in capsys.readouterr().err
    assert not (tmp_path / "a.csv").exists()
    assert main(["calibrate", "coil", "--acquire", str(tmp_path / "b.csv"), "--supply", bench.supply_path]) == 2
    assert "--balance is required with --acquire" in capsys.readouterr().err


def test_the_plan_swaps_the_leads_once_per_position_and_repeats_each_reading():
    steps = coil_steps(CoilPlan((2e-3, 4e-3), (0.2, 0.4), repeats=2))
    assert [(s.position_m * 1e3, s.polarity, s.current_A) for s in steps[:6]] == [
        (2, "+", 0.0), (2, "+", 0.2), (2, "+", 0.2), (2, "+", 0.4), (2, "+", 0.4), (2, "-", 0.0)]
    assert [s.polarity for s in steps if s.current_A == 0] == ["+", "-", "-", "+", "+"]
    assert [s.index for s in steps] == list(range(len(steps)))
    assert {s.polarity for s in coil_steps(CoilPlan((2e-3, 4e-3, 6e-3), (0.2,), reverse=False))} == {"+"}


@pytest.mark.parametrize("fields, message", [
    ({"repeats": 0}, "repeats: 0 is outside the allowed range 1..100"),
    ({"voltage_limit_V": 31.0}, "voltage_limit_V: 31 V is outside the allowed range 0 < V <= 30 V"),
    ({"currents_A": (-0.5,)}, "currents_A: -0.5 A is outside the allowed range"),
    ({"positions_m": (float("nan"),)}, "positions_mm: nan is not a finite position"),
])
def test_plan_fields_are_checked(fields, message):
    with pytest.raises(CoilPlanError, match=re.escape(message)):
        CoilPlan(**{"positions_m": (2e-3,), "currents_A": (0.5,), **fields})


def test_a_file_is_never_overwritten_and_resumes_only_with_its_own_header_and_complete_rows(tmp_path):
    path = tmp_path / "balance.csv"
    DataLog.create(path, HEADER, {"x": 1}, ["note"]).close()
    with pytest.raises(DataLogError, match=rf"{path} exists: continue it with --resume {path}"):
        DataLog.create(path, HEADER, {}, [])
    with pytest.raises(DataLogError, match=r"header 'position_mm,current_A,mass_g,voltage_V,polarity,step' is not"):
        DataLog.resume(path, ["time_s", "displacement_mm"])
    with path.open("a") as stream:
        stream.write("2,0,25.3")
    with pytest.raises(DataLogError, match="the last row is incomplete"):
        DataLog.resume(path, HEADER)
    (tmp_path / "typed.csv").write_text("position_mm,current_A,mass_g\n")
    with pytest.raises(DataLogError, match=r"no '# plan:' line \(not written by --acquire\)"):
        DataLog.resume(tmp_path / "typed.csv", HEADER)


def test_resuming_with_another_plan_is_refused(bench, tmp_path, capsys):
    path = tmp_path / "balance.csv"
    DataLog.create(path, HEADER, CoilPlan(POSITIONS_M, (0.5,)).to_json(), []).close()
    assert main(coil_command(bench, "--resume", str(path), "--currents", "0.25")) == 2
    assert "differs from the file's" in capsys.readouterr().err

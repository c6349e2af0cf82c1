"""``capsule-rig model point|sweep|map``: one run as a real subprocess, the others in process."""

import csv
import json
import subprocess
import sys

import pytest

from rig.cli import main

POINT_KEYS = {
    "velocity_mm_s",
    "max_force_mN",
    "period_multiplicity",
    "touches_k1",
    "touches_k2",
    "capsule_sticks",
    "converged",
}
SWEEP_COLUMNS = {
    "branch",
    "period_ms",
    "duty",
    "force_mN",
    "velocity_mm_s",
    "max_force_mN",
    "period_multiplicity",
    "touches_k1",
    "touches_k2",
    "converged",
}


def process(*args):
    return subprocess.run([sys.executable, "-m", "rig.cli", "model", *args], capture_output=True, text=True, timeout=120)


@pytest.fixture
def cli(cli_in_process):
    """``capsule-rig model ARGS`` in process."""
    return lambda *args, cwd=None: cli_in_process("model", *args, cwd=cwd)


def test_point_json():
    r = process("point", "--period-ms", "26.839", "--duty", "0.8", "--force-mN", "6.8", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert POINT_KEYS <= set(out)
    assert out["velocity_mm_s"] == pytest.approx(5.00, rel=1e-3)
    assert out["max_force_mN"] == pytest.approx(64.66, rel=1e-3)
    assert out["touches_k2"] is True and out["converged"] is True and out["period_multiplicity"] == 1


def test_point_with_calibration_file_and_text_output(tmp_path, cli):
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"version": 1, "values": {"mu": {"value": 50.0, "uncertainty": 0.1}}}))
    r = cli("point", "--period-ms", "30", "--duty", "0.8", "--force-mN", "6.8", "--params", str(cal))
    assert r.returncode == 0, r.stderr
    assert "V_avg = 0 mm/s" in r.stdout and "capsule sticks: true" in r.stdout


def test_sweep_csv_and_plot(tmp_path, cli):
    out, png = tmp_path / "sweep.csv", tmp_path / "sweep.png"
    r = cli("sweep", "--period-ms", "25:27:0.5", "--duty", "0.8", "--force-mN", "6.8", "--out", str(out), "--plot", str(png))
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(out.open()))
    assert SWEEP_COLUMNS <= set(rows[0])
    assert len(rows) == 15
    assert {row["branch"] for row in rows} == {"rest", "forward", "backward"}
    assert sorted({float(row["period_ms"]) for row in rows}) == [25.0, 25.5, 26.0, 26.5, 27.0]
    assert all(row["converged"] == "true" for row in rows)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_map_50_by_50_csv_and_plot(tmp_path, cli):
    out, png = tmp_path / "map.csv", tmp_path / "map.png"
    r = cli(
        "map", "--period-ms", "20:78.8:1.2", "--duty", "0.1:0.884:0.016", "--force-mN", "6.8",
        "--out", str(out), "--plot", str(png), "--workers", "2", "--no-progress",
    )
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 2500
    assert len({row["period_ms"] for row in rows}) == 50 and len({row["duty"] for row in rows}) == 50
    impacting = {row["impacting"] for row in rows}
    assert impacting == {"true", "false"}
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, names",
    [
        (["point", "--period-ms", "30", "--duty", "1.2", "--force-mN", "6.8"], "--duty"),
        (["point", "--period-ms", "0", "--duty", "0.5", "--force-mN", "6.8"], "--period-ms"),
        (["point", "--period-ms", "abc", "--duty", "0.5", "--force-mN", "6.8"], "--period-ms"),
        (["sweep", "--period-ms", "50:20:0.5", "--duty", "0.8", "--force-mN", "6.8"], "--period-ms"),
        (["sweep", "--period-ms", "20:50:1", "--duty", "0.1:0.5:0.1", "--force-mN", "6.8"], "--period-ms/--duty"),
        (["map", "--period-ms", "20:50:1", "--duty", "0:0.5:0.1", "--force-mN", "6.8"], "--duty"),
        (["map", "--period-ms", "20:50:1", "--duty", "0.5", "--force-mN", "6.8", "--workers", "0"], "--workers"),
        (["map", "--period-ms", "20:50:1", "--duty", "0.5", "--force-mN", "1:2:1"], "--force-mN"),
    ],
)
def test_bad_arguments_get_one_line_and_exit_2(args, names, capsys):
    """In process (the same parser and handlers), so the many cases stay cheap."""
    assert main(["model", *args]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and names in lines[0] and not captured.out


def test_map_help_offers_a_range_only_where_one_is_accepted(capsys):
    with pytest.raises(SystemExit):
        main(["model", "map", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "period [ms] (value or start:stop:step)" in text
    assert "(0, 1) (value or start:stop:step)" in text
    assert "P_d [mN] (value)" in text


def test_params_file_with_a_wrong_field(tmp_path, cli):
    bad = tmp_path / "p.json"
    bad.write_text(json.dumps({"stiffnes": 62.0}))
    r = cli("point", "--period-ms", "30", "--duty", "0.5", "--force-mN", "6.8", "--params", str(bad))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "--params" in r.stderr and "stiffnes" in r.stderr


def test_map_on_a_dask_scheduler(tmp_path, cli):
    distributed = pytest.importorskip("dask.distributed")
    out = tmp_path / "map.csv"
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        r = cli(
            "map", "--period-ms", "26.839:32.4958:5.6568", "--duty", "0.8", "--force-mN", "6.8",
            "--dask", cluster.scheduler_address, "--out", str(out), "--no-progress",
        )
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(out.open()))
    assert [row["period_ms"] for row in rows] == ["26.839", "32.4958"]
    assert [round(float(row["velocity_mm_s"]), 2) for row in rows] == [5.00, 5.00]
    assert [round(float(row["max_force_mN"]), 1) for row in rows] == [64.7, 11.5]


@pytest.mark.parametrize(
    "args, words",
    [
        (["sweep", "--period-ms", "20:50", "--duty", "0.8"], ["--period-ms", "'20:50'", "start:stop:step"]),
        (["sweep", "--period-ms", "20:50:0", "--duty", "0.8"], ["--period-ms", "step '0'", "start:stop:step"]),
        (["map", "--period-ms", "20:50:1", "--duty", "0.1:x:0.1"], ["--duty", "stop 'x'", "start:stop:step"]),
        (["continue", "--period-ms", "20:50:1:2", "--duty", "0.8"], ["--period-ms", "start:stop[:step]"]),
        (["continue", "--period-ms", "50:20:1", "--duty", "0.8"], ["--period-ms", "'50:20:1'", "stop must be > start"]),
        (["continue", "--period-ms", "20:50:-1", "--duty", "0.8"], ["--period-ms", "step '-1'", "must be > 0"]),
    ],
)
def test_one_range_syntax_and_its_errors_name_option_value_and_form(args, words, capsys):
    assert main(["model", *args, "--force-mN", "6.8"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and all(w in err for w in words), err


def test_continue_takes_a_step_as_the_largest_parameter_change(tmp_path, cli):
    out = tmp_path / "branch.csv"
    r = cli("continue", "--period-ms", "24:27:0.25", "--duty", "0.8", "--force-mN", "6.8", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    periods = [float(row["period_ms"]) for row in csv.DictReader(out.open()) if row["branch"] == "0"]
    assert min(periods) <= 24.01 and max(periods) >= 26.99
    assert max(abs(b - a) for a, b in zip(periods, periods[1:])) <= 0.25 * 1.1

"""Safe-speed optimisation and the two-parameter curves behind it."""

import json

import numpy as np
import pytest

from sim_bench.continuation.optimise import optimise
from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams

PARAMS = ModelParams()
FORCE = 6.8e-3


def _grid_around(period, duty, half_t, half_d, n=10):
    for t in period + np.linspace(-half_t, half_t, n):
        for d in duty + np.linspace(-half_d, half_d, n):
            if 0.1 <= d <= 0.9 and 20e-3 <= t <= 80e-3:
                yield t, d, steady_state(PARAMS, Excitation(period=t, duty=d, force=FORCE))


@pytest.fixture(scope="module")
def fastest():
    return optimise(PARAMS, FORCE, max_force=11.05e-3)


def test_max_speed_under_force_cap_beats_a_refined_brute_force_grid(fastest):
    assert fastest.max_force <= 11.05e-3 * (1 + 1e-9)
    assert np.max(np.abs(fastest.orbit.multipliers)) < 1.0
    # the optimum is the attractor reached from rest there
    at = steady_state(PARAMS, Excitation(period=fastest.period, duty=fastest.duty, force=FORCE))
    assert at.velocity == pytest.approx(fastest.velocity, rel=1e-6)
    for half_t, half_d in ((1e-3, 0.04), (0.05e-3, 0.002)):
        feasible = [s.velocity for _, _, s in _grid_around(fastest.period, fastest.duty, half_t, half_d)
                    if s.converged and s.max_force <= 11.05e-3]
        assert feasible
        assert max(feasible) <= fastest.velocity * (1 + 1e-9)


def test_least_force_for_a_wanted_speed_beats_a_refined_grid():
    best = optimise(PARAMS, FORCE, velocity=4.5e-3)
    assert best.velocity == pytest.approx(4.5e-3, rel=1e-8)
    for half_t, half_d in ((1e-3, 0.04), (0.05e-3, 0.002)):
        # grid points at least as fast as wanted need at least as much force
        fast = [s.max_force for _, _, s in _grid_around(best.period, best.duty, half_t, half_d)
                if s.converged and s.velocity >= 4.5e-3]
        assert all(f >= best.max_force * (1 - 1e-9) for f in fast)


@pytest.fixture
def model_cli(cli_in_process):
    """``capsule-rig model ARGS`` in process."""
    return lambda *args: cli_in_process("model", *args)


def test_cli_optimise_and_iso_force_curve(tmp_path, fastest, capsys, model_cli):
    from rig.cli import main

    proc = model_cli("optimise", "--max-force-mN", "11.05")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["period_ms"] == pytest.approx(fastest.period * 1e3, rel=1e-6)
    assert out["velocity_mm_s"] == pytest.approx(fastest.velocity * 1e3, rel=1e-6)
    csv_path = tmp_path / "iso.csv"
    assert main(["model", "curve", "--kind", "force", "--value", "11.05", "--start-period-ms", "40",
                 "--start-duty", "0.8", "--out", str(csv_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["curves"]) == 1 and out["curves"][0]["points"] > 20
    assert out["extremum"]["velocity_mm_s"] == pytest.approx(fastest.velocity * 1e3, rel=1e-6)
    rows = csv_path.read_text().splitlines()
    assert rows[0].startswith("period_ms,duty,force_mN,velocity_mm_s,max_force_mN,stable,curve")
    assert all(abs(float(r.split(",")[4]) - 11.05) < 1e-8 for r in rows[1:])


def test_cli_grazing_curves_plot(tmp_path, model_cli):
    png = tmp_path / "grazing.png"
    proc = model_cli("curve", "--kind", "grazing", "--period-range-ms", "30:34", "--duty-range", "0.7:0.85",
                "--plot", str(png), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["curves"] and all(abs(p["period_ms"] - 32) < 2.01 for p in out["points"])
    assert png.stat().st_size > 10_000

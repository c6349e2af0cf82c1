"""Continuation of the capsule's periodic orbits: exact Jacobians, branches, special points, curves, CLI."""

import json

import numpy as np
import pytest

from sim_bench.continuation.analysis import continue_orbits, orbit_from_steady_state
from sim_bench.continuation.curves import CurveProblem, follow_special_points
from sim_bench.continuation.shooting import ShootingMap
from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams

PARAMS = ModelParams()
FORCE = 6.8e-3


@pytest.fixture(scope="module")
def result():
    """The paper's Fig. 3 continuation: T over 20-50 ms at D = 0.8, P_d = 6.8 mN."""
    return continue_orbits(PARAMS, Excitation(period=0.03, duty=0.8, force=FORCE), "period", (0.020, 0.050))


def _fd_jacobian(sm, ev, h):
    lam = ev.parameters
    scales = np.r_[ev.scales, lam]
    jac = np.zeros((4, 6))
    for j in range(6):
        step = h * scales[j]
        zp, zm, lp, lm = ev.z.copy(), ev.z.copy(), lam.copy(), lam.copy()
        if j < 3:
            zp[j] += step
            zm[j] -= step
        else:
            lp[j - 3] += step
            lm[j - 3] -= step
        a, b = sm.evaluate(zp, lp, ev.multiplicity), sm.evaluate(zm, lm, ev.multiplicity)
        jac[:3, j] = (a.image - b.image) / (2 * step)
        jac[3, j] = (a.displacement - b.displacement) / (2 * step)
    return jac * scales[None, :] / np.r_[ev.scales, ev.scales[0]][:, None]


@pytest.mark.parametrize("period, n", [(26.839e-3, 1), (32.4958e-3, 1), (30e-3, 2), (50e-3, 1)])
def test_exact_jacobian_matches_finite_differences(period, n):
    sm = ShootingMap(PARAMS)
    ev = orbit_from_steady_state(sm, np.array([period, 0.8, FORCE]))
    assert ev.multiplicity == n
    exact = np.vstack([np.hstack([ev.monodromy, ev.parameter_jacobian]), ev.displacement_gradient])
    exact = exact * np.r_[ev.scales, ev.parameters][None, :] / np.r_[ev.scales, ev.scales[0]][:, None]
    fd = _fd_jacobian(sm, ev, 1e-7)
    err = np.abs(fd - exact)
    # a capsule stuck at phase 0 makes the map only piecewise smooth in Vc (second-order kink)
    stuck_start = ev.z[2] == 0.0
    smooth_cols = [0, 1, 3, 4, 5] if stuck_start else list(range(6))
    assert err[:, smooth_cols].max() < 1e-5 * max(1.0, np.abs(exact).max())
    assert err.max() < 1e-3 * max(1.0, np.abs(exact).max())


def test_paper_test_points_are_fixed_points():
    sm = ShootingMap(PARAMS)
    p1 = orbit_from_steady_state(sm, np.array([26.8390e-3, 0.8, FORCE]))
    p2 = orbit_from_steady_state(sm, np.array([32.4958e-3, 0.8, FORCE]))
    assert p1.velocity == pytest.approx(5.00e-3, rel=1e-3) and p1.max_force == pytest.approx(64.66e-3, rel=1e-3)
    assert p2.velocity == pytest.approx(5.00e-3, rel=1e-3) and p2.max_force == pytest.approx(11.528e-3, rel=1e-3)


def test_branch_points_stable_agree_with_steady_state_unstable_are_fixed_points(result):
    points = [p for br in result.branches for p in br.points]
    stable = [p for p in points if np.max(np.abs(p.multipliers)) < 0.999]
    unstable = [p for p in points if not p.stable]
    assert len(stable) > 100 and len(unstable) > 20
    assert {p.evaluation.multiplicity for p in stable} == {1, 2}
    for p in stable:
        ev = p.evaluation
        lam = ev.parameters
        # started nearby: the orbit's state with Xr and Vr perturbed by 1e-9 of their scales
        # (next to folds and grazing corners the basins are far smaller than the orbit)
        xr, vr = ev.z[0] + 1e-9 * ev.scales[0], ev.z[1] + 1e-9 * ev.scales[1]
        x0 = np.array([xr, vr + ev.z[2], 0.0, ev.z[2]])
        ss = steady_state(PARAMS, Excitation(period=lam[0], duty=lam[1], force=lam[2]), x0)
        assert ss.converged and ss.multiplicity == ev.multiplicity
        assert ss.velocity == pytest.approx(ev.velocity, rel=1e-6, abs=1e-12)
        assert ss.max_force == pytest.approx(ev.max_force, rel=1e-6)
    for p in unstable:
        assert p.evaluation.residual_norm < 1e-10


def test_continuation_in_force_and_duty():
    for parameter, exc, bounds in (
        ("force", Excitation(period=0.032, duty=0.8, force=FORCE), (5.0e-3, 7.0e-3)),
        ("duty", Excitation(period=0.040, duty=0.8, force=FORCE), (0.76, 0.84)),
    ):
        res = continue_orbits(PARAMS, exc, parameter, bounds, max_multiplicity=1)
        main = res.branches[0]
        values = [p.value for p in main.points]
        assert min(values) == pytest.approx(bounds[0]) and max(values) == pytest.approx(bounds[1])
        assert all(p.evaluation.residual_norm < 1e-10 for p in main.points)
        for _, sp in res.special_points:
            assert sp.condition is not None and abs(sp.condition) < 1e-8
        if parameter == "force":
            # at P_d = 6.8059 mN the k2 contact's onset flips a multiplier across -1 within 1e-9 m of
            # penetration: one grazing point carrying the period doubling, not a period doubling beside it
            induced = [sp for _, sp in res.special_points if sp.induced == "period_doubling"]
            assert len(induced) == 1 and induced[0].kind == "grazing" and induced[0].constraint == "k2"
            assert induced[0].value == pytest.approx(6.80586e-3, abs=1e-8)
            _assert_jump_across(induced[0], -1.0)
            assert not [sp for _, sp in res.special_points
                        if sp.kind == "period_doubling" and abs(sp.value - induced[0].value) < 1e-6]


def _assert_jump_across(sp, target):
    """The multipliers either side of sp's grazing layer lie on opposite sides of target; the crossing is within it."""
    before, after = (np.real(np.prod(np.array(side) - target)) for side in sp.multiplier_jump)
    assert before * after < 0, sp.multiplier_jump
    crossing = sp.crossing.evaluation
    assert 0.0 < -(crossing.xr_min + PARAMS.gap2) <= 1e-9 or 0.0 < crossing.xr_max - PARAMS.gap1 <= 1e-9


def test_fold_curves_keep_a_multiplier_at_one(result):
    curves = follow_special_points(ShootingMap(PARAMS), result, "fold", ((0.020, 0.050), (0.70, 0.90)))
    assert curves
    for curve in curves:
        assert len(curve.points) > 3
        for ev in curve.points:
            assert np.min(np.abs(ev.multipliers - 1.0)) < 1e-8


def test_special_points_found_and_defining_conditions_hold(result):
    kinds = {sp.kind for _, sp in result.special_points}
    assert {"grazing", "fold", "period_doubling", "stick_boundary", "mode_change"} <= kinds
    for _, sp in result.special_points:
        assert sp.condition is not None, sp
        # multiplier +-1, penetration [m], A_f - Pf [N], new segment length [s] or tangency gap
        assert abs(sp.condition) < 1e-8, sp
        if sp.kind == "grazing":
            assert sp.constraint in ("k1", "k2")
            ev = sp.point.evaluation
            if sp.constraint == "k2" and sp.bracket < 1e-6:
                assert ev.xr_min + PARAMS.gap2 == pytest.approx(0.0, abs=1e-8) or abs(sp.condition) < 1e-12
    folds = [sp for _, sp in result.special_points if sp.kind == "fold"]
    for sp in folds:
        mu = sp.point.evaluation.multipliers
        assert np.min(np.abs(mu - 1.0)) < 1e-8
    # the k2 contact's onset at grazing flips a multiplier across +1 at T = 25.996 and 45.387 ms
    # (the branch turns at its corner there) and across -1 at T = 32.030 ms
    induced = [sp for _, sp in result.special_points if sp.induced is not None]
    assert [(sp.kind, sp.constraint, sp.induced) for sp in induced] == [
        ("grazing", "k2", "fold"), ("grazing", "k2", "period_doubling"), ("grazing", "k2", "fold")]
    assert [sp.value for sp in induced] == pytest.approx([25.9963e-3, 32.0298e-3, 45.3868e-3], abs=1e-7)
    for sp in induced:
        _assert_jump_across(sp, -1.0 if sp.induced == "period_doubling" else 1.0)
    # the capsule at rest starts to move where A_f = Pf
    start = [sp for _, sp in result.special_points if sp.kind == "stick_boundary" and sp.point.velocity == 0.0]
    assert start and abs(start[0].point.max_force - PARAMS.friction_force) < 1e-8


def test_period_two_branch_from_each_period_doubling(result):
    doubled = [br for br in result.branches if br.multiplicity == 2]
    # smooth period doublings and those induced by grazing alike
    pds = [sp.doubling_orbit for br in result.branches if br.multiplicity == 1 for sp in br.special
           if sp.doubling_orbit is not None]
    assert len(pds) == 2 and doubled
    for orbit in pds:
        ends = [v for br in doubled for v in (br.points[0].value, br.points[-1].value)]
        assert min(abs(e - orbit.value) for e in ends) < 0.1e-3
    for br in doubled:
        for p in br.points[1:]:
            half = ShootingMap(PARAMS).evaluate(p.evaluation.z, p.evaluation.parameters, 1)
            assert half.residual_norm > 1e-7  # a true period-2 orbit
            assert p.evaluation.residual_norm < 1e-10


def test_period_two_branch_switched_onto_at_a_grazing_induced_period_doubling(result):
    """From the induced period doubling at T = 32.03 ms alone, the period-2 branch is found that ends at 28.74 ms."""
    from sim_bench.continuation.analysis import switch_period_doubling
    from sim_bench.continuation.branch import Continuation, StepControl

    sm = ShootingMap(PARAMS)
    sp = next(sp for _, sp in result.special_points if sp.induced == "period_doubling")
    branch = switch_period_doubling(sm, Continuation(sm, "period", result.fixed, 1), sp, result.bounds, StepControl())
    assert branch is not None and branch.multiplicity == 2
    assert abs(branch.points[0].value - sp.crossing.value) < 0.1e-3
    smooth = next(sp for _, sp in result.special_points if sp.kind == "period_doubling")
    assert abs(branch.points[-1].value - smooth.value) < 0.1e-3
    for p in branch.points[1:]:
        assert sm.evaluate(p.evaluation.z, p.evaluation.parameters, 1).residual_norm > 1e-7
        assert p.evaluation.residual_norm < 1e-10


def test_grazing_curve_passes_through_one_parameter_grazing_points(result):
    """The k2 grazing curve in (T, D), started off the line D = 0.8, meets it at the T-continuation's grazings."""
    from scipy.optimize import brentq

    sm = ShootingMap(PARAMS)
    seed = orbit_from_steady_state(sm, np.array([32.5e-3, 0.78, FORCE]))
    problem = CurveProblem(sm, "grazing_k2", 0.0, FORCE)
    curve = problem.follow(seed, ((0.020, 0.050), (0.70, 0.90)))
    crossings = []
    for a, b in zip(curve.points, curve.points[1:]):
        if (a.parameters[1] - 0.8) * (b.parameters[1] - 0.8) < 0:
            ya, yb = problem.to_y(a), problem.to_y(b)
            chord = yb - ya
            normal = chord / np.linalg.norm(chord)

            def duty_gap(theta):
                return problem.correct(ya + theta * chord, normal)[1].parameters[1] - 0.8

            theta = brentq(duty_gap, 0.0, 1.0, xtol=1e-14)
            on_line = problem.correct(ya + theta * chord, normal)[1]
            assert abs(on_line.xr_min + PARAMS.gap2) < 1e-10
            crossings.append(on_line.parameters[0])
    grazing = [sp.value for br in result.branches if br.multiplicity == 1 for sp in br.special
               if sp.kind == "grazing" and sp.constraint == "k2" and sp.point.evaluation.xr_min + PARAMS.gap2 > -1e-9]
    assert len(crossings) == 3
    for period in crossings:
        assert min(abs(g - period) for g in grazing) < 1e-6 * period


@pytest.fixture
def model_cli(cli_in_process):
    """``capsule-rig model ARGS`` in process."""
    return lambda *args: cli_in_process("model", *args)


def test_cli_continue_json_csv_plot(tmp_path, model_cli):
    out, plot = tmp_path / "branch.csv", tmp_path / "branch.png"
    proc = model_cli("continue", "--period-ms", "24:27", "--duty", "0.8", "--force-mN", "6.8",
                "--out", str(out), "--plot", str(plot), "--json")
    assert proc.returncode == 0, proc.stderr
    points = json.loads(proc.stdout)
    kinds = {p["kind"] for p in points}
    assert {"grazing", "fold"} <= kinds
    for p in points:
        assert {"kind", "period_ms", "velocity_mm_s", "max_force_mN"} <= set(p)
        assert 24 <= p["period_ms"] <= 27
        if p["kind"] == "grazing":
            assert p["constraint"] in ("k1", "k2")
    lines = out.read_text().splitlines()
    assert lines[0].startswith("branch,multiplicity,period_ms") and len(lines) > 20
    assert plot.stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, needle",
    [
        (("continue", "--period-ms", "20:50", "--duty", "1.5", "--force-mN", "6.8"), "--duty"),
        (("continue", "--period-ms", "50:20", "--duty", "0.8", "--force-mN", "6.8"), "--period-ms"),
        (("continue", "--period-ms", "30", "--duty", "0.8", "--force-mN", "6.8"), "range"),
        (("continue", "--period-ms", "20:50", "--duty", "0.8", "--force-mN", "-1"), "--force-mN"),
        (("continue", "--period-ms", "20:50", "--duty", "0.8", "--force-mN", "6.8", "--max-multiplicity", "0"),
         "--max-multiplicity"),
        (("optimise", "--max-force-mN", "-1"), "--max-force-mN"),
        (("optimise", "--velocity-mm-s", "4", "--duty-range", "0.5:1.2"), "--duty-range"),
        (("curve", "--kind", "velocity", "--start-period-ms", "40", "--start-duty", "0.8"), "--value"),
        (("curve", "--kind", "force", "--value", "11", "--start-period-ms", "-3", "--start-duty", "0.8"),
         "--start-period-ms"),
    ],
)
def test_cli_bad_arguments_one_line_exit_2(args, needle, capsys):
    from rig.cli import main

    assert main(["model", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1

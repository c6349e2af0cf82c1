"""The RL (coil current) excitation: closed form against solve_ivp, limits and the periodic current."""

import math

import numpy as np
import pytest

from sim_bench.benchmarks.ivp_reference import reference_steady_state, reference_trajectory
from sim_bench.benchmarks.model import REGIME_POINTS
from sim_bench.coil import CoilDrive, on_phase_current_factor
from sim_bench.model import simulate, steady_state
from sim_bench.model.modes import mode_coefficients, pack, rl_particular
from sim_bench.params import Excitation, ModelParams

TAU = CoilDrive().time_constant  # the bench coil's L/R, about 1.27 ms

EXPECTED_REGIME = {
    "stationary capsule": lambda s: s.velocity == 0.0 and s.capsule_sticks,
    "forward sliding, no contact (P2)": lambda s: s.velocity > 0 and not (s.touches_k1 or s.touches_k2),
    "contact with k2 (P1)": lambda s: s.touches_k2 and not s.touches_k1,
    "contact with k1 (G1 = 0.2 mm)": lambda s: s.touches_k1,
    "period-2 orbit": lambda s: s.multiplicity == 2,
    "backward progression": lambda s: s.velocity < 0,
}


def test_bench_coil_time_constant_is_milliseconds():
    assert 1e-3 < TAU < 3e-3


@pytest.mark.parametrize("label, overrides, period, duty, force", REGIME_POINTS, ids=[p[0] for p in REGIME_POINTS])
def test_rl_orbit_agrees_with_solve_ivp(label, overrides, period, duty, force):
    params = ModelParams(**overrides)
    ex = Excitation(period=period, duty=duty, force=force, time_constant=TAU)
    ours = steady_state(params, ex)
    assert ours.converged and EXPECTED_REGIME[label](ours)
    # the reference integrates from our orbit's start and iterates until its own orbit closes
    ref = reference_steady_state(params, ex, rtol=1e-12, x0=ours.state, tol=1e-10)
    assert ref.converged and ref.multiplicity == ours.multiplicity
    assert ours.velocity == pytest.approx(ref.velocity, rel=1e-8, abs=1e-13)
    assert ours.max_force == pytest.approx(ref.max_force, rel=1e-7)


def test_rl_orbit_differs_from_the_rectangle():
    params = ModelParams()
    rect = steady_state(params, Excitation(period=0.026839, duty=0.8, force=6.8e-3))
    rl = steady_state(params, Excitation(period=0.026839, duty=0.8, force=6.8e-3, time_constant=TAU))
    assert abs(rl.max_force - rect.max_force) > 1e-3 * rect.max_force


def test_simulation_from_rest_starts_with_zero_current_and_matches_solve_ivp():
    params = ModelParams()
    ex = Excitation(period=0.026839, duty=0.8, force=6.8e-3, time_constant=TAU)
    r = simulate(params, ex, 4 * ex.period, sample_rate=1e4)
    assert r.fe[0] == 0.0
    # the first pulse rises as P (1 - exp(-t / tau))
    k = 10  # 1 ms
    assert r.fe[k] == pytest.approx(ex.force * -math.expm1(-r.t[k] / TAU), rel=1e-12)
    y, fe = reference_trajectory(params, ex, 4, rtol=1e-12)
    scale = np.array([1e-3, 0.05, 1e-3, 0.05])
    assert np.max(np.abs(r.final_state - y) / scale) < 1e-8
    assert r.final_force == pytest.approx(fe, rel=1e-10)
    assert any(e.kind == "k2_contact_begin" for e in r.events)


def test_periodic_current_repeats_and_has_the_coil_modules_mean():
    params = ModelParams()
    ex = Excitation(period=0.03, duty=0.6, force=6.8e-3, time_constant=2e-3)
    fe0, fe_off = ex.periodic_forces
    s = steady_state(params, ex)
    r = simulate(params, ex, 3 * ex.period, x0=s.state, sample_rate=2e5, initial_force=fe0)
    assert r.final_force == pytest.approx(fe0, rel=1e-12)
    on = (r.t % ex.period) < ex.on_time
    t_on = r.t[on & (r.t < ex.on_time)]
    mean_on = np.trapezoid(r.fe[on & (r.t < ex.on_time)], t_on) / (t_on[-1] - t_on[0])
    factor = on_phase_current_factor(1.0, 2e-3, ex.on_time, ex.period)
    assert mean_on == pytest.approx(factor * ex.force, rel=1e-3)
    # the orbit started from its periodic current closes after one period
    one = simulate(params, ex, ex.period, x0=s.state, initial_force=fe0)
    x_end = one.final_state
    x0 = s.state
    assert abs((x_end[0] - x_end[2]) - (x0[0] - x0[2])) < 1e-9 * 1e-3
    assert one.final_force == pytest.approx(fe0, rel=1e-12)
    assert fe_off == pytest.approx(one.fe[np.searchsorted(one.t, ex.on_time)], rel=1e-9)


def test_short_time_constant_approaches_the_rectangle():
    params = ModelParams()
    rect = steady_state(params, Excitation(period=0.0324958, duty=0.8, force=6.8e-3))
    near = steady_state(params, Excitation(period=0.0324958, duty=0.8, force=6.8e-3, time_constant=1e-8))
    assert near.velocity == pytest.approx(rect.velocity, rel=1e-5)
    assert near.max_force == pytest.approx(rect.max_force, rel=1e-5)


def _resonant_damping(tau: float) -> float:
    """c [N s/m] for which -1/tau is a real eigenvalue of the stuck, contact-free mode."""
    p = ModelParams()
    lam = 1.0 / tau
    alpha = (lam * lam + p.k / p.m_magnet) / (2.0 * lam)
    return 2.0 * p.m_magnet * alpha


def test_resonant_forcing_uses_the_secular_solution_and_matches_solve_ivp():
    tau = 1.5e-3
    params = ModelParams(c=_resonant_damping(tau))
    p = pack(params, 6.8e-3, tau)
    _, _, _, alpha, w0sq, _ = mode_coefficients(p, 0, 0, 6.8e-3)
    b0, b1, delta = rl_particular(alpha, w0sq, 1.0 / tau, 1.0)
    assert b0 == 0.0 and b1 != 0.0 and abs(delta) < 1e-9 / tau
    ex = Excitation(period=0.02, duty=0.5, force=6.8e-3, time_constant=tau)
    r = simulate(params, ex, 2 * ex.period)
    y, _ = reference_trajectory(params, ex, 2, rtol=1e-12)
    scale = np.array([1e-4, 0.05, 1e-4, 0.05])
    assert np.max(np.abs(r.final_state - y) / scale) < 1e-8
    # just off resonance the motion is continuous in the damping
    off = ModelParams(c=params.c * (1 + 1e-7))
    r_off = simulate(off, ex, 2 * ex.period)
    assert np.max(np.abs(r_off.final_state - r.final_state) / scale) < 1e-5
    further = ModelParams(c=params.c * 1.2)
    y, _ = reference_trajectory(further, ex, 2, rtol=1e-12)
    assert np.max(np.abs(simulate(further, ex, 2 * ex.period).final_state - y) / scale) < 1e-8


def test_time_constant_must_be_finite_and_non_negative():
    with pytest.raises(ValueError):
        Excitation(period=0.03, duty=0.5, force=1e-3, time_constant=-1e-3)
    with pytest.raises(ValueError):
        Excitation(period=0.03, duty=0.5, force=1e-3, time_constant=math.inf)
    assert Excitation(period=0.03, duty=0.5, force=1e-3).time_constant == 0.0


def test_sweep_and_map_take_the_time_constant():
    from sim_bench.model import map as model_map
    from sim_bench.model import sweep

    params = ModelParams()
    periods = np.array([0.026839, 0.0324958])
    r = sweep(params, periods, 0.8, 6.8e-3, time_constant=TAU, branches=("rest", "forward"))
    assert r.time_constant == TAU and r.excitation(1).time_constant == TAU
    for i, t in enumerate(periods):
        s = steady_state(params, Excitation(period=t, duty=0.8, force=6.8e-3, time_constant=TAU))
        assert r.branches["rest"].velocity[i] == s.velocity
    rect = sweep(params, periods, 0.8, 6.8e-3, branches=("rest",))
    assert not np.array_equal(rect.branches["rest"].max_force, r.branches["rest"].max_force)
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        m = model_map(params, periods, [0.8], 6.8e-3, time_constant=TAU, executor=pool)
    assert m.time_constant == TAU
    np.testing.assert_array_equal(m.table.velocity[0], r.branches["rest"].velocity)


def test_cli_time_constant_option(capsys):
    import json

    from rig.cli import main

    args = ["model", "point", "--period-ms", "26.839", "--duty", "0.8", "--force-mN", "6.8", "--json"]
    assert main(args) == 0
    rect = json.loads(capsys.readouterr().out)
    assert main(args + ["--time-constant-ms", f"{TAU * 1e3!r}"]) == 0
    rl = json.loads(capsys.readouterr().out)
    s = steady_state(ModelParams(), Excitation(period=26.839e-3, duty=0.8, force=6.8e-3, time_constant=TAU))
    assert rl["velocity_mm_s"] == pytest.approx(s.velocity * 1e3, rel=1e-12)
    assert rl["max_force_mN"] != pytest.approx(rect["max_force_mN"], rel=1e-3)
    assert main(args + ["--time-constant-ms", "-1"]) == 2
    assert "--time-constant-ms" in capsys.readouterr().err


def test_a_drive_far_faster_than_the_coil_averages_to_its_duty():
    """Periods far below L/R: the current settles at the duty's share of V/R, no 0/0."""
    assert on_phase_current_factor(1.0, 1.0, 1e-20, 3e-20) == pytest.approx(1 / 3)
    assert on_phase_current_factor(1.0, 1.0, 1e-9, 4e-9) == pytest.approx(1 / 4, rel=1e-6)

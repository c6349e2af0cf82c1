"""Steady-state iteration: acceleration, continuation starts, multiplicity and the monodromy."""

import numpy as np
import pytest

from sim_bench.continuation import ShootingMap
from sim_bench.model import period_map, steady_state
from sim_bench.params import Excitation, ModelParams

P = ModelParams()


@pytest.mark.parametrize("period", [22e-3, 26.839e-3, 29.15e-3, 40e-3, 55e-3])
def test_newton_finds_the_attractor_of_plain_iteration(period):
    ex = Excitation(period=period, duty=0.8, force=6.8e-3)
    fast = steady_state(P, ex)
    slow = steady_state(P, ex, accelerate=False, max_periods=5000)
    assert fast.converged and slow.converged
    assert fast.multiplicity == slow.multiplicity
    assert fast.velocity == pytest.approx(slow.velocity, rel=1e-7, abs=1e-12)
    assert fast.max_force == pytest.approx(slow.max_force, rel=1e-7)
    if fast.accelerated:
        assert fast.spectral_radius < 1


def test_period_two_orbit_averages_over_both_periods():
    ex = Excitation(period=29.15e-3, duty=0.8, force=6.8e-3)
    s = steady_state(P, ex)
    assert s.multiplicity == 2
    one = steady_state(P, ex, x0=s.state, max_multiplicity=1, max_periods=50, accelerate=False)
    assert not one.converged and one.message


def test_orbit_state_restarts_on_the_orbit():
    ex = Excitation(period=35e-3, duty=0.8, force=6.8e-3)
    s = steady_state(P, ex)
    again = steady_state(P, ex, x0=s.state, accelerate=False)
    assert again.converged and again.periods <= 2
    assert again.velocity == pytest.approx(s.velocity, rel=1e-8)


def test_runaway_is_reported():
    s = steady_state(P, Excitation(period=30e-3, duty=0.8, force=20e-3))
    assert not s.converged and "without bound" in s.message


def test_monodromy_matches_finite_differences():
    """The exact Jacobian (flow matrices and saltation at stick events) for continuation methods."""
    ex = Excitation(period=32.4958e-3, duty=0.8, force=6.8e-3)
    s = steady_state(P, ex)
    z = np.array([s.state[0] - s.state[2], s.state[1] - s.state[3], s.state[3]])
    image = period_map(P, ex, z)
    assert np.allclose(image.z, z, atol=1e-12)
    assert image.displacement / ex.period == pytest.approx(s.velocity, rel=1e-8)
    assert image.max_force == pytest.approx(s.max_force, rel=1e-12)
    z = z + np.array([1e-7, 1e-4, 2e-4])  # a sliding start, off the orbit
    jac = period_map(P, ex, z).jacobian
    fd = np.zeros((3, 3))
    steps = np.array([1e-10, 1e-8, 1e-8])
    for i in range(3):
        plus, minus = z.copy(), z.copy()
        plus[i] += steps[i]
        minus[i] -= steps[i]
        fd[:, i] = (period_map(P, ex, plus).z - period_map(P, ex, minus).z) / (2 * steps[i])
    assert np.allclose(jac, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
    assert max(abs(np.linalg.eigvals(period_map(P, ex, image.z, 2).jacobian))) < 1


def test_bad_settings():
    ex = Excitation(period=30e-3, duty=0.8, force=6.8e-3)
    with pytest.raises(ValueError):
        steady_state(P, ex, max_periods=0)
    with pytest.raises(ValueError, match="x0"):
        steady_state(P, ex, x0=[0.0, np.nan, 0.0, 0.0])


@pytest.mark.parametrize("period", [28.5706e-3, 28.73e-3, 28.74e-3])
def test_period_one_orbit_with_closure_error_at_the_tolerance_is_period_one(period):
    """Next to the period doubling at T ~ 28.74 ms a multiplier near -1 makes a Newton fixed point
    of P^2 close P^1 only to about its tolerance: still one orbit, not two."""
    ex = Excitation(period=period, duty=0.8, force=6.8e-3)
    s = steady_state(P, ex)
    plain = steady_state(P, ex, accelerate=False, max_periods=20000)
    assert s.converged and plain.converged
    assert s.multiplicity == plain.multiplicity == 1
    assert s.residual < 1e-10
    assert s.velocity == pytest.approx(plain.velocity, rel=1e-7)
    assert s.max_force == pytest.approx(plain.max_force, rel=1e-7)


@pytest.mark.parametrize("period", [28.75e-3, 28.76e-3, 30e-3, 32.01e-3, 32.02e-3])
def test_period_two_orbits_between_the_period_doublings_stay_period_two(period):
    """The stable period-2 branch between T ~ 28.74 and 32.03 ms, each orbit a located fixed point of P^2."""
    ex = Excitation(period=period, duty=0.8, force=6.8e-3)
    lam = [ex.period, ex.duty, ex.force]
    shooting = ShootingMap(P)
    s = steady_state(P, ex)
    z = np.array([s.state[0] - s.state[2], s.state[1] - s.state[3], s.state[3]])
    orbit = shooting.correct(z, lam, 2)
    assert shooting.evaluate(orbit.z, lam, 1).residual_norm > 1e-5  # two distinct states at phase 0
    assert s.converged and s.multiplicity == 2
    assert s.velocity == pytest.approx(orbit.velocity, rel=1e-7)
    x0 = np.array([orbit.z[0] + orbit.z[2], orbit.z[1] + orbit.z[2], 0.0, orbit.z[2]])
    again = steady_state(P, ex, x0=x0)
    assert again.converged and again.multiplicity == 2 and again.periods <= 2


def test_slowly_rotating_transient_is_not_a_period_three_orbit():
    """A stuck capsule clear of both stops whose light damping and period make P^3 nearly the identity.

    Multipliers rho e^(+-i theta) with theta = 4 pi / 3 + 0.003 and rho^3 = 0.99: after about
    4100 periods the iterates close after three periods to 1e-10 while the one-period closure
    is still above 1e-8, and only some 1500 periods later is the orbit converged.
    """
    wn = np.sqrt(P.k / P.m_magnet)
    alpha = -np.log(0.99) * wn / (3 * (4 * np.pi / 3 + 0.003))
    params = ModelParams(c=2 * P.m_magnet * alpha, gap2=1.6e-3)
    period = (4 * np.pi / 3 + 0.003) / np.sqrt(wn**2 - alpha**2)
    ex = Excitation(period=period, duty=0.5, force=2e-3)
    for accelerate in (False, True):
        s = steady_state(params, ex, accelerate=accelerate, max_periods=20000)
        assert s.converged and s.multiplicity == 1 and s.velocity == 0.0
        assert s.capsule_sticks and s.residual < 1e-10


def test_stuck_start_jacobian_keeps_the_magnet_speed():
    """From a capsule stuck at phase 0, a Vc perturbation slides it briefly and it re-sticks with the
    magnet's speed kept: dVr/dVc = 1 at the start; period_map agrees with the continuation's map and
    with finite differences."""
    shooting = ShootingMap(P)
    for period, duty in ((32.4958e-3, 0.8), (20e-3, 0.8), (30e-3, 0.8)):
        ex = Excitation(period=period, duty=duty, force=6.8e-3)
        s = steady_state(P, ex)
        z = np.array([s.state[0] - s.state[2], s.state[1] - s.state[3], s.state[3]])
        assert z[2] == 0.0 and s.capsule_sticks
        image = period_map(P, ex, z, s.multiplicity)
        exact = shooting.evaluate(z, [period, duty, ex.force], s.multiplicity).monodromy
        assert np.allclose(image.jacobian, exact, rtol=1e-9, atol=1e-12)
        assert np.abs(image.jacobian[:, 2]).max() > 0.05
        scales = shooting.scales(ex.force)
        for i in range(3):
            for step in (1e-7, -1e-7):  # one-sided differences: in Vc the map has a second-order kink
                side = z.copy()
                side[i] += step * scales[i]
                fd = (period_map(P, ex, side, s.multiplicity).z - image.z) / step / scales
                assert np.allclose(fd, image.jacobian[:, i] * scales[i] / scales, rtol=1e-4, atol=1e-5)

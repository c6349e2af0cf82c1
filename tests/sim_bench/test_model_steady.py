"""Steady-state iteration: acceleration, continuation starts, multiplicity and the monodromy."""

import numpy as np
import pytest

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

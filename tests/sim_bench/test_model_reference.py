"""Closed-form solver against an independent solve_ivp integration with event functions."""

import pytest

from sim_bench.benchmarks.ivp_reference import reference_steady_state
from sim_bench.benchmarks.model import REGIME_POINTS
from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams

EXPECTED_REGIME = {
    "stationary capsule": lambda s: s.velocity == 0.0 and s.capsule_sticks,
    "forward sliding, no contact (P2)": lambda s: s.velocity > 0 and not (s.touches_k1 or s.touches_k2),
    "contact with k2 (P1)": lambda s: s.touches_k2 and not s.touches_k1,
    "contact with k1 (G1 = 0.2 mm)": lambda s: s.touches_k1,
    "period-2 orbit": lambda s: s.multiplicity == 2,
    "backward progression": lambda s: s.velocity < 0,
}


@pytest.mark.parametrize("label, overrides, period, duty, force", REGIME_POINTS, ids=[p[0] for p in REGIME_POINTS])
def test_agrees_with_solve_ivp(label, overrides, period, duty, force):
    params = ModelParams(**overrides)
    ex = Excitation(period=period, duty=duty, force=force)
    ours = steady_state(params, ex)
    ref = reference_steady_state(params, ex, rtol=1e-10)
    assert ours.converged and ref.converged
    assert EXPECTED_REGIME[label](ours)
    assert ours.multiplicity == ref.multiplicity
    assert ours.velocity == pytest.approx(ref.velocity, rel=1e-4, abs=1e-9)
    assert ours.max_force == pytest.approx(ref.max_force, rel=1e-4)

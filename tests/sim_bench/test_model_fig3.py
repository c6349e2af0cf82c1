"""The paper's published check values (Fig. 3, D = 0.8, P_d = 6.8 mN, Table 2), from rest."""

import pytest

from sim_bench.model import steady_state
from sim_bench.params import Excitation, ModelParams


@pytest.mark.parametrize(
    "period, velocity, max_force",
    [(26.8390e-3, 5.00e-3, 64.6633e-3), (32.4958e-3, 5.00e-3, 11.5282e-3)],
    ids=["P1", "P2"],
)
@pytest.mark.parametrize("accelerate", [True, False], ids=["newton", "plain"])
def test_fig3_points(period, velocity, max_force, accelerate):
    s = steady_state(ModelParams(), Excitation(period=period, duty=0.8, force=6.8e-3), accelerate=accelerate)
    assert s.converged and s.multiplicity == 1
    assert s.velocity == pytest.approx(velocity, rel=1e-3)
    assert s.max_force == pytest.approx(max_force, rel=1e-3)


def test_p1_impacts_k2_and_p2_does_not():
    p = ModelParams()
    p1 = steady_state(p, Excitation(period=26.8390e-3, duty=0.8, force=6.8e-3))
    p2 = steady_state(p, Excitation(period=32.4958e-3, duty=0.8, force=6.8e-3))
    assert p1.touches_k2 and not p2.touches_k2
    assert not p1.touches_k1 and not p2.touches_k1
    assert p1.max_force > 5 * p2.max_force

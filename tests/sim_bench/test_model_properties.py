"""Property tests over the paper's parameter box: T in [20, 80] ms, D in [0.1, 0.9], P_d in [4, 30] mN."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_bench.model import simulate, steady_state
from sim_bench.params import Excitation, ModelParams

PARAMS = ModelParams()
PF = PARAMS.friction_force

excitations = st.builds(
    Excitation,
    period=st.floats(20e-3, 80e-3),
    duty=st.floats(0.1, 0.9),
    force=st.floats(4e-3, 30e-3),
)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(excitations)
def test_steady_state_converges_or_says_so(ex):
    s = steady_state(PARAMS, ex, max_periods=400)
    assert isinstance(s.converged, bool)
    if s.converged:
        assert s.message == "" and s.residual < 1e-10 and 1 <= s.multiplicity <= 8
        assert np.isfinite(s.velocity) and s.max_force >= 0 and s.xr_min <= s.xr_max
        assert s.touches_k2 == (s.xr_min < -PARAMS.gap2)
    else:
        assert s.message
    if ex.duty * ex.force > PF:
        assert not s.converged and "without bound" in s.message


@settings(max_examples=25, deadline=None)
@given(excitations)
def test_stuck_capsule_does_not_move_and_friction_holds(ex):
    r = simulate(PARAMS, ex, 3 * ex.period, sample_rate=50_000)
    stuck = (r.mode // 2) % 3 == 0
    assert np.all(r.vc[stuck] == 0.0)
    assert np.all(np.abs(r.fmc[stuck]) <= PF * (1 + 1e-9))
    segments = simulate(PARAMS, ex, 3 * ex.period)  # one row per mode segment start
    stuck_segment = (segments.mode[:-1] // 2) % 3 == 0
    assert np.all(np.diff(segments.xc)[stuck_segment] == 0.0)
    assert np.all(segments.vc[:-1][stuck_segment] == 0.0)
    for a, b in zip(r.events, r.events[1:]):
        assert a.time <= b.time and a.mode_after == b.mode_before
    never_slides = ex.force < PF and not any(e.kind.startswith("slip") for e in r.events)
    if never_slides:
        assert np.all(r.xc == 0.0)


@settings(max_examples=40, deadline=None)
@given(
    excitations,
    st.floats(-0.3e-3, 2.0e-3),
    st.floats(-0.3, 0.3),
    st.floats(-0.05, 0.05),
)
def test_any_start_state_gives_a_consistent_event_chain(ex, xr, vr, vc):
    """From arbitrary states (into either constraint, sliding either way) nothing is lost or doubled."""
    r = simulate(PARAMS, ex, 2 * ex.period, x0=[xr, vr + vc, 0.0, vc])
    assert np.all(np.isfinite(r.xc)) and r.t[-1] == 2 * ex.period
    for a, b in zip(r.events, r.events[1:]):
        assert a.time <= b.time and a.mode_after == b.mode_before
    assert sum(e.kind == "forcing_off" for e in r.events) == 2
    assert sum(e.kind == "forcing_on" for e in r.events) == 2
    begins = sum(e.kind == "k1_contact_begin" for e in r.events)
    ends = sum(e.kind == "k1_contact_end" for e in r.events)
    assert abs(begins - ends) <= 1

"""Time series, event bookkeeping and the awkward cases of event location."""

import math

import numpy as np
import pytest

from sim_bench.model import simulate, steady_state
from sim_bench.model.modes import homogeneous, mode_coefficients, pack
from sim_bench.params import Excitation, ModelParams

EX = Excitation(period=26.839e-3, duty=0.8, force=6.8e-3)


def _chain_is_consistent(result):
    """Every event starts in the mode the previous one ended in; times never go back."""
    for a, b in zip(result.events, result.events[1:]):
        assert b.time >= a.time
        assert b.mode_before == a.mode_after


def test_series_and_events():
    r = simulate(ModelParams(), EX, 10 * EX.period, sample_rate=20_000)
    assert r.t[0] == 0 and r.t[-1] == pytest.approx(10 * EX.period, abs=1 / 20_000)
    for name in ("xc", "xm", "vc", "vm", "mode", "fmc"):
        assert getattr(r, name).shape == r.t.shape
    _chain_is_consistent(r)
    offs = [e.time for e in r.events if e.kind == "forcing_off"]
    ons = [e.time for e in r.events if e.kind == "forcing_on"]
    assert offs == pytest.approx([(n + 0.8) * EX.period for n in range(10)], abs=1e-15)
    assert ons == pytest.approx([n * EX.period for n in range(1, 11)], abs=1e-15)
    kinds = {e.kind for e in r.events}
    assert {"stick", "slip_forward", "k2_contact_begin", "k2_contact_end"} <= kinds


def test_velocity_is_derivative_of_position():
    r = simulate(ModelParams(), EX, 3 * EX.period, sample_rate=200_000)
    dt = r.t[1] - r.t[0]
    vc_fd = np.gradient(r.xc, dt)
    vm_fd = np.gradient(r.xm, dt)
    assert np.median(np.abs(vc_fd - r.vc)) < 1e-4 * np.abs(r.vc).max()
    assert np.median(np.abs(vm_fd - r.vm)) < 1e-4 * np.abs(r.vm).max()


def test_simulation_reaches_the_steady_orbit():
    params = ModelParams()
    s = steady_state(params, EX)
    r = simulate(params, EX, 4 * EX.period, x0=s.state)
    end = r.final_state
    assert end[3] == pytest.approx(s.state[3], abs=1e-9)
    assert end[0] - end[2] == pytest.approx(s.state[0] - s.state[2], abs=1e-10)
    assert (end[2] - s.state[2]) / (4 * EX.period) == pytest.approx(s.velocity, rel=1e-6)


def test_event_list_without_sample_rate_is_exact_at_events():
    r = simulate(ModelParams(), EX, 2 * EX.period)
    assert r.t[-1] == pytest.approx(2 * EX.period)
    pf = ModelParams().friction_force
    stuck = (r.mode // 2) % 3 == 0
    assert np.all(np.abs(r.fmc[stuck]) <= pf * (1 + 1e-9))


def test_slip_beginning_at_the_start_and_at_a_forcing_edge():
    """|fmc| = Pf exactly at t = 0 as the forcing switches on (P_d > Pf): one slip, at once.

    Then the first slip from rest placed exactly on the switch-off edge: both
    events are listed once.
    """
    p = ModelParams()
    ex = Excitation(period=0.03, duty=0.5, force=20e-3)
    x0 = [p.friction_force / p.k, 0.0, 0.0, 0.0]
    r0 = simulate(p, ex, 0.2 * ex.period, x0=x0)
    _chain_is_consistent(r0)
    first = r0.events[0]
    assert first.kind == "slip_forward" and first.time < 1e-9
    assert sum(e.kind == "slip_forward" for e in r0.events if e.time < 1e-3) == 1
    first_slip = next(e for e in simulate(p, EX, EX.period).events if e.kind == "slip_forward")
    edge = Excitation(period=first_slip.time / EX.duty, duty=EX.duty, force=EX.force)
    r = simulate(p, edge, edge.period)
    _chain_is_consistent(r)
    at_edge = sorted(e.kind for e in r.events if abs(e.time - first_slip.time) < 1e-12)
    assert at_edge == ["forcing_off", "slip_forward"]


@pytest.mark.parametrize("offset", [1e-9, 1e-12, 0.0, -1e-12, -1e-9])
def test_grazing_contact_is_paired_or_absent(offset):
    """A stuck magnet whose first maximum just reaches, touches or misses k1."""
    p = ModelParams(mu=10.0)  # the capsule never slips
    fe = 6.8e-3
    pk = pack(p, fe)
    _, _, xeq, alpha, w0sq, _ = mode_coefficients(pk, 0, 0, fe)
    t_max = math.pi / math.sqrt(w0sq - alpha**2)
    z_top, _ = homogeneous(-xeq, 0.0, t_max, alpha, w0sq)
    gap1 = xeq + z_top + offset
    params = ModelParams(mu=10.0, gap1=gap1)
    r = simulate(params, Excitation(period=0.1, duty=0.9, force=fe), 1.5 * t_max)
    _chain_is_consistent(r)
    begins = [e for e in r.events if e.kind == "k1_contact_begin"]
    ends = [e for e in r.events if e.kind == "k1_contact_end"]
    assert len(begins) == len(ends) <= 1
    if offset > 1e-10:
        assert not begins


def test_constraints_meeting_at_one_point():
    """G1 = G2 = 0: leaving k1 and entering k2 happen at the same instant, both listed."""
    params = ModelParams(gap1=0.0, gap2=0.0)
    r = simulate(params, Excitation(period=0.04, duty=0.5, force=6.8e-3), 0.2)
    _chain_is_consistent(r)
    k1_end = [e.time for e in r.events if e.kind == "k1_contact_end"]
    k2_begin = [e.time for e in r.events if e.kind == "k2_contact_begin"]
    assert k1_end and k2_begin
    for t in k1_end:
        assert min(abs(np.array(k2_begin) - t)) < 1e-9


def test_bad_arguments():
    with pytest.raises(ValueError, match="t_end"):
        simulate(ModelParams(), EX, 0.0)
    with pytest.raises(ValueError, match="sample_rate"):
        simulate(ModelParams(), EX, 0.1, sample_rate=-1)
    with pytest.raises(ValueError, match="x0"):
        simulate(ModelParams(), EX, 0.1, x0=[0.0, 1.0])

"""The feedforward table: monotone segments, inversion inside the box, the gentlest segment, excluded stretches."""

import numpy as np
import pytest

from rig.control import FeedforwardTable
from sim_bench.params import ModelParams

U = np.linspace(0.3, 0.9, 13)
# rises to an impacting peak at 0.5, dips to 0.6, rises to 0.75, falls to the box's end
V = np.interp(U, [0.3, 0.5, 0.6, 0.75, 0.9], [0.0, 3e-3, 2e-3, 5e-3, 2e-3])
A_F = np.where(U < 0.7, 0.15, 0.011)


def table(**kwargs):
    return FeedforwardTable("duty", 0.035, 6.8e-3, U, V, A_F, **kwargs)


def test_segments_are_the_monotone_runs_sharing_their_turning_points():
    segments = table().segments
    assert [s.u_range for s in segments] == [pytest.approx(r) for r in [(0.3, 0.5), (0.5, 0.6), (0.6, 0.75), (0.75, 0.9)]]
    assert [s.increasing for s in segments] == [True, False, True, False]


def test_a_short_dip_between_two_runs_the_same_way_is_stepped_over():
    v = np.interp(U, [0.3, 0.5, 0.55, 0.9], [0.0, 3e-3, 2.6e-3, 6e-3])
    t = FeedforwardTable("duty", 0.035, 6.8e-3, U, v)
    assert [s.u_range for s in t.segments] == [pytest.approx((0.3, 0.9))]
    u, clamped = t.segments[0].invert(2.8e-3)
    assert not clamped and np.interp(u, U, v) == pytest.approx(2.8e-3) and u < 0.5
    u, _ = t.segments[0].invert(3.2e-3)
    assert u > 0.55 and np.interp(u, U, v) == pytest.approx(3.2e-3)


def test_a_speed_is_inverted_exactly_on_its_segment_and_clamped_outside():
    falling = table().segments[-1]
    u, clamped = falling.invert(3.5e-3)
    assert not clamped and np.interp(u, U, V) == pytest.approx(3.5e-3)
    assert falling.invert(9e-3) == (pytest.approx(0.75), True)
    assert falling.invert(-1e-3) == (pytest.approx(0.9), True)


def test_the_gentlest_segment_that_reaches_the_speed_is_chosen_unless_the_current_one_reaches_it():
    t = table()
    chosen = t.segment_for(2.5e-3)
    assert chosen is t.segments[-1]          # A_f 11 mN against 150 mN on the others
    assert t.segment_for(2.5e-3, prefer=t.segments[0]) is t.segments[0]
    assert t.segment_for(2.5e-3, prefer=t.segments[0]).contains(2.5e-3)
    assert t.segment_for(4.5e-3, prefer=t.segments[0]) is not t.segments[0]


def test_an_unreachable_speed_gets_the_segment_that_comes_closest():
    t = table()
    assert t.segment_for(6e-3).velocity_range[1] == pytest.approx(5e-3)
    assert t.segment_for(-1e-3) is t.segments[0]


def test_excluded_points_end_segments_so_no_command_lies_among_them():
    usable = (U < 0.55) | (U > 0.8)
    t = table(usable=usable)
    for segment in t.segments:
        assert np.all(usable[np.isin(U, segment.u)])
        for v in np.linspace(-1e-3, 6e-3, 15):
            u, _ = segment.invert(v)
            assert segment.u_range[0] <= u <= segment.u_range[1]


def test_a_table_with_no_monotone_usable_stretch_is_refused():
    with pytest.raises(ValueError, match="nowhere monotone"):
        table(usable=np.arange(U.size) % 2 == 0)
    with pytest.raises(ValueError, match="ascend"):
        FeedforwardTable("duty", 0.035, 6.8e-3, U[::-1], V)
    with pytest.raises(ValueError, match="actuate"):
        FeedforwardTable("force", 0.035, 6.8e-3, U, V)


def test_drive_puts_the_actuated_value_in_its_place():
    assert table().drive(0.6) == (0.035, 0.6)
    assert FeedforwardTable("period", 0.8, 6.8e-3, [0.02, 0.05], [1e-3, 2e-3]).drive(0.03) == (0.03, 0.8)


def test_the_model_table_reaches_the_check_point_and_honours_the_force_limit():
    t = FeedforwardTable.from_model(ModelParams(), "period", (20e-3, 40e-3), 0.8, 6.8e-3, points=21)
    assert t.velocity_at(26.839e-3) == pytest.approx(5.0e-3, rel=0.05)
    limited = FeedforwardTable.from_model(ModelParams(), "duty", (0.3, 0.9), 0.035, 6.8e-3, 1.27e-3, points=25,
                                          max_force_N=20e-3)
    assert all(np.all(s.max_force <= 20e-3) for s in limited.segments)
    assert limited.segment_for(2.5e-3).contains(2.5e-3)
    refused = FeedforwardTable.from_model(ModelParams(), "duty", (0.3, 0.9), 0.035, 6.8e-3, points=25,
                                          allowed=lambda period, duty: duty <= 0.6)
    assert max(s.u_range[1] for s in refused.segments) <= 0.6 + 1e-12

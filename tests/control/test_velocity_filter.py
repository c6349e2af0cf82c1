"""The speed filter: whole drive periods, exact on a ramp with a periodic step ripple, nothing before a full window."""

import numpy as np
import pytest

from rig.control import VelocityFilter

PERIOD = 0.035
SPEED = 2.5e-3


def stepping(t):
    """A capsule that steps SPEED * PERIOD over the first 60 % of each period, then sticks."""
    n, phase = np.divmod(t, PERIOD)
    return SPEED * PERIOD * (n + np.minimum(1.0, phase / PERIOD / 0.6))


def test_the_window_holds_whole_drive_periods():
    f = VelocityFilter(0.35)
    assert f.window(0.035) == pytest.approx(0.35)
    assert f.window(0.04) == pytest.approx(0.36)
    assert f.window(0.3) == pytest.approx(0.6)


def test_no_speed_before_frames_span_a_window():
    f = VelocityFilter(0.35)
    for t in np.arange(0.0, 0.34, 1 / 60):
        f.add(t, SPEED * t)
        assert f.velocity(t, PERIOD) is None
    f.add(0.36, SPEED * 0.36)
    assert f.velocity(0.36, PERIOD) == pytest.approx(SPEED)


def test_the_stepping_ripple_averages_out_over_whole_periods():
    f = VelocityFilter(0.35)
    errors = []
    for t in np.arange(0.0, 5.0, 1 / 60) + 0.004:
        f.add(t, float(stepping(t)), 1e-5)
        v = f.velocity(t, PERIOD)
        if v is not None:
            errors.append(v - SPEED)
    assert np.max(np.abs(errors)) < 0.04 * SPEED
    assert abs(np.mean(errors)) < 0.005 * SPEED


def test_noise_of_the_tracker_is_averaged_and_lost_frames_are_skipped():
    rng = np.random.default_rng(3)
    f = VelocityFilter(0.35)
    speeds = []
    for t in np.arange(0.0, 10.0, 1 / 60):
        x = SPEED * t + rng.normal(0.0, 1e-5) if rng.random() > 0.1 else float("nan")
        f.add(t, x, 1e-5)
        if (v := f.velocity(t, PERIOD)) is not None:
            speeds.append(v)
    assert np.std(speeds) < 3e-5        # sigma * sqrt(12 / (N W^2)) = 0.023 mm/s for 19 frames over 0.35 s
    assert np.mean(speeds) == pytest.approx(SPEED, rel=0.01)


def test_frames_weigh_by_their_uncertainty():
    f = VelocityFilter(0.1, min_periods=1)
    for t in np.arange(0.0, 0.2, 0.01):
        f.add(t, SPEED * t, 1e-6)
    f.add(0.2, 1.0, 1e3)             # a wild frame that the tracker says it barely knows
    assert f.velocity(0.2, 0.1) == pytest.approx(SPEED, rel=1e-6)

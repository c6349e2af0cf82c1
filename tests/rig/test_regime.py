"""Impacting or not from the capsule alone: the exact model's displacements, as a camera sees them."""

import numpy as np
import pytest

from rig.data.regime import FRAMES_PER_PERIOD, detect_regime, min_frame_rate_hz
from sim_bench.model import steady_state
from sim_bench.model.window import capsule_positions
from sim_bench.params import Excitation, ModelParams

FORCE = 6.8e-3
WINDOW = (0.5, 1.5)
TRACKER_SIGMA = 9e-6


def _filmed(period: float, duty: float, fps: float, noise: float, seed: int = 0):
    """Model displacement from rest at the frames of a camera at ``fps``, with Gaussian noise [m]."""
    t = np.arange(0.0, WINDOW[1] + 1e-9, 1.0 / fps) + 0.3 / fps
    x = capsule_positions(ModelParams(), Excitation(period=period, duty=duty, force=FORCE), t)
    x = x + np.random.default_rng(seed).normal(0.0, noise, t.size)
    return t, x, np.full(t.size, TRACKER_SIGMA), np.zeros(t.size, dtype=bool)


def _impacts(period: float, duty: float) -> bool:
    orbit = steady_state(ModelParams(), Excitation(period=period, duty=duty, force=FORCE))
    return orbit.touches_k1 or orbit.touches_k2


@pytest.mark.parametrize("period, duty", [(0.05, 0.8), (0.03, 0.35), (0.08, 0.65)])
def test_an_impacting_orbit_shows_a_significant_backward_step(period, duty):
    assert _impacts(period, duty)
    estimate = detect_regime(*_filmed(period, duty, min_frame_rate_hz(period), TRACKER_SIGMA), period, duty, WINDOW)
    assert estimate.impacting is True, estimate.reason
    assert estimate.confidence > 0.999 and estimate.p_value < 1e-3
    assert estimate.backward_step > 15e-6 and estimate.backward_step > 5 * estimate.backward_step_uncertainty


@pytest.mark.parametrize("period, duty, noise", [(0.02, 0.8, TRACKER_SIGMA), (0.02, 0.5, TRACKER_SIGMA), (0.04, 0.8, 2e-6)])
def test_a_non_impacting_orbit_is_called_so_with_the_power_to_have_seen_a_step(period, duty, noise):
    assert not _impacts(period, duty)
    estimate = detect_regime(*_filmed(period, duty, min_frame_rate_hz(period), noise), period, duty, WINDOW)
    assert estimate.impacting is False, estimate.reason
    assert estimate.confidence == estimate.detection_power > 0.9
    assert estimate.p_value > 1e-3


def test_noise_free_forward_motion_is_not_an_impact():
    estimate = detect_regime(*_filmed(0.04, 0.8, 2 * min_frame_rate_hz(0.04), 0.0), 0.04, 0.8, WINDOW)
    assert estimate.impacting is False and estimate.backward_step < 1e-7


def test_below_the_minimum_frame_rate_it_cannot_tell():
    period = 0.05
    assert min_frame_rate_hz(period) == pytest.approx(FRAMES_PER_PERIOD / period)
    estimate = detect_regime(*_filmed(period, 0.8, 0.6 * min_frame_rate_hz(period), TRACKER_SIGMA), period, 0.8, WINDOW)
    assert estimate.impacting is None and estimate.confidence == 0.0
    assert "frame rate" in estimate.reason
    assert estimate.frame_rate_hz == pytest.approx(0.6 * min_frame_rate_hz(period), rel=1e-6)


def test_lost_frames_are_left_out_and_a_lost_track_cannot_tell():
    period, duty = 0.05, 0.8
    t, x, sigma, lost = _filmed(period, duty, min_frame_rate_hz(period), TRACKER_SIGMA)
    lost = np.random.default_rng(3).random(t.size) < 0.3
    x = np.where(lost, x + 5e-3, x)
    estimate = detect_regime(t, x, sigma, lost, period, duty, WINDOW)
    assert estimate.impacting is True and estimate.frames == np.count_nonzero(~lost & (t >= WINDOW[0]) & (t <= WINDOW[1]))
    gone = t > 0.7
    estimate = detect_regime(t, np.where(gone, np.nan, x), sigma, gone, period, duty, WINDOW)
    assert estimate.impacting is None and "cycles" in estimate.reason


def test_too_noisy_a_track_to_rule_out_an_impact_cannot_tell():
    estimate = detect_regime(*_filmed(0.04, 0.8, min_frame_rate_hz(0.04), 40e-6), 0.04, 0.8, WINDOW)
    assert estimate.impacting is None and estimate.detection_power < 0.5


def test_a_drive_that_is_not_one_is_refused():
    t, x, sigma, lost = _filmed(0.05, 0.8, min_frame_rate_hz(0.05), 0.0)
    with pytest.raises(ValueError, match="duty"):
        detect_regime(t, x, sigma, lost, 0.05, 1.0, WINDOW)


@pytest.mark.slow
def test_on_the_twin_filmed_and_tracked_it_agrees_with_the_twins_contacts():
    from rig.engine.plan import TrialSpec
    from rig.checks.regime import film_trial

    for period, duty in [(0.08, 0.2), (0.04, 0.8)]:
        trial = TrialSpec(index=0, setting=0, repeat=0, period=period, duty=duty, force=FORCE,
                          cycles=round(1.5 / period), settle=0.5, rest=0.0)
        checked = film_trial(trial, min_frame_rate_hz(period), seed=0)
        assert checked.touched is (duty < 0.5)
        assert checked.agrees, checked.estimate.reason

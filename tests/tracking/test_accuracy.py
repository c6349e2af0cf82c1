"""Tracking accuracy on rendered films with known truth (real MJPG/MP4V files)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bench.camera import CameraConfig
from tracking import track_video

from tracking_films import film, ramp


def _rms_px(result, f) -> float:
    good = ~result.lost
    track = np.stack([result.x_px, result.y_px], axis=1)[good]
    truth = f.truth_px[good]
    err = (track - track[0]) - (truth - truth[0])
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def test_clean_film_subpixel_scale_and_velocity(clean_film):
    r = track_video(clean_film.path, marker_mm=10.0, window=(0.1, 2.1), exposure_s=0.0)
    assert r.frames == len(clean_film.truth_px) and r.frames_lost == 0
    assert _rms_px(r, clean_film) <= 0.05
    assert abs(r.mm_per_px * clean_film.camera.config.px_per_mm - 1.0) <= 0.002
    assert r.sync_time_s == pytest.approx(clean_film.sync_s, abs=1e-3)
    assert r.v_avg_mm_s == pytest.approx(5.0, rel=0.01)
    assert r.v_avg_sigma_mm_s < 0.05
    assert r.window_s == pytest.approx((0.1, 2.1))
    truth_mm = clean_film.truth_mm - clean_film.truth_mm[0]
    assert np.nanmax(np.abs(r.x_mm - truth_mm)) < 0.02


def test_noise_blur_flicker_compression_together(degraded_film):
    r = track_video(degraded_film.path)
    assert r.frames_lost == 0
    assert _rms_px(r, degraded_film) <= 0.15
    assert np.all(r.confidence[1:] > 0.8)
    assert r.sync_time_s == pytest.approx(degraded_film.sync_s, abs=1e-3)


def test_backward_motion_has_negative_velocity(films_dir):
    t, x = ramp(-5e-3, 0.2)
    f = film(films_dir, "backward", CameraConfig(width=640, height=360, px_per_mm=5.0, marker_mm=8.0), t, x, 0.2, 1.2, codec="MP4V")
    r = track_video(f.path, marker_mm=8.0)
    assert r.v_avg_mm_s == pytest.approx(-5.0, rel=0.02)
    assert r.v_avg_mm_s < 0


def test_tilt_and_lens_distortion_corrected_with_camera_model(films_dir):
    t, x = ramp(5e-3, 0.1)
    cfg = CameraConfig(width=960, height=540, px_per_mm=7.5, tilt_deg=6.0, distortion=(-0.05, 0.0), marker_mm=8.0)
    f = film(films_dir, "tilted", cfg, t, x, 0.1, 1.3)
    optics = f.camera.optics
    r = track_video(f.path, marker_mm=8.0, camera_matrix=optics.camera_matrix, dist_coeffs=optics.dist_coeffs)
    assert "homography" in r.scale_source
    truth = f.truth_mm - f.truth_mm[0]
    assert np.nanmax(np.abs(r.x_mm - truth)) < 0.02
    assert r.v_avg_mm_s == pytest.approx(5.0, rel=0.01)


def _stick_slip(period_s: float, slip_s: float, step_m: float, t_end: float):
    """Capsule at rest, then slides ``step_m`` with a half-sine velocity in ``slip_s``, each period."""
    t = np.arange(0.0, t_end, 1e-4)
    k, phase = np.floor(t / period_s), np.mod(t, period_s)
    stick = period_s - slip_s
    s = np.clip((phase - stick) / slip_s, 0.0, 1.0)
    return t, step_m * (k + (s - np.sin(2 * np.pi * s) / (2 * np.pi))), stick


def test_stick_slip_tracked_without_lag_or_smoothing(films_dir):
    period, slip = 0.25, 0.1
    t, x, stick = _stick_slip(period, slip, 1.25e-3, 3.0)
    cfg = CameraConfig(width=640, height=360, px_per_mm=6.0, fps=120.0, marker_mm=8.0, noise_sigma=2.0)
    f = film(films_dir, "stickslip", cfg, t, x, 0.0, 1.5)
    r = track_video(f.path, marker_mm=8.0, velocity_method="savgol", velocity_window_frames=5)
    truth = f.truth_mm - f.truth_mm[0]
    err = r.x_mm - truth
    assert r.frames_lost == 0
    assert np.sqrt(np.mean(err**2)) < 0.01
    lags = range(-3, 4)
    misfit = [np.nanmean((np.roll(r.x_mm, lag) - truth)[4:-4] ** 2) for lag in lags]
    assert lags[int(np.argmin(misfit))] == 0
    phase = np.mod(f.truth_t, period)
    resting = (phase > 0.02) & (phase < stick - 0.03)
    peak = np.nanmax(np.abs(r.velocity_mm_s))
    assert peak > 15.0
    assert np.nanmax(np.abs(r.velocity_mm_s[resting])) < 0.03 * peak
    assert r.v_avg_mm_s == pytest.approx(5.0, rel=0.03)

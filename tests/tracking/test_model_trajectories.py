"""The capsule model's own stick-slip trajectories at the paper's test points P1, P2
(T = 26.839 and 32.4958 ms, D = 0.8, P_d = 6.8 mN, V_avg = 5 mm/s), filmed at 600 fps."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory, write_video
from sim_bench.model import simulate
from sim_bench.params import Excitation, ModelParams
from tracking import track_video

FPS = 600.0
PX_PER_MM = 8.0


@pytest.mark.parametrize("period_s", [0.026839, 0.0324958], ids=["P1", "P2"])
def test_model_stick_slip_tracked_without_lag_or_smoothing(tmp_path, period_s):
    rate = 50_000.0
    sim = simulate(ModelParams(), Excitation(period=period_s, duty=0.8, force=6.8e-3), t_end=0.95, sample_rate=rate)
    cfg = CameraConfig(width=640, height=256, px_per_mm=PX_PER_MM, fps=FPS, marker_mm=6.0, noise_sigma=2.0)
    film = write_video(SyntheticCamera(cfg), Trajectory(sim.t, sim.xc), tmp_path / "model.avi",
                       duration_s=0.3, t_start=0.6)
    truth = np.array([r.xc_m for r in film.truth]) * 1e3
    truth -= truth[0]
    r = track_video(film.path, marker_mm=6.0, sync=False, velocity_method="central")
    assert r.frames_lost == 0
    err_px = (r.x_mm - truth) * PX_PER_MM
    assert np.sqrt(np.mean(err_px**2)) < 0.05
    lags = list(range(-3, 4))
    misfit = [np.mean((np.roll(r.x_mm, lag) - truth)[4:-4] ** 2) for lag in lags]
    assert lags[int(np.argmin(misfit))] == 0
    frame_t = 0.6 + np.arange(r.frames) / FPS
    half = 0.5 / FPS
    stuck = np.array([np.all(sim.vc[(sim.t >= t - half) & (sim.t <= t + half)] == 0.0) for t in frame_t])
    runs = np.split(np.flatnonzero(stuck), np.flatnonzero(np.diff(np.flatnonzero(stuck)) > 1) + 1)
    runs = [run for run in runs if run.size >= 3]
    assert len(runs) >= 5
    for run in runs:
        assert np.ptp(r.x_mm[run]) * PX_PER_MM < 0.12
    sliding = np.abs(np.gradient(truth, 1 / FPS)) > 5.0
    assert np.mean(np.abs(r.velocity_mm_s[sliding])) > 5.0
    model_v = (truth[-1] - truth[0]) / (r.t_s[-1] - r.t_s[0])
    assert r.v_avg_mm_s == pytest.approx(model_v, rel=0.01)
    assert model_v == pytest.approx(5.0, rel=0.05)

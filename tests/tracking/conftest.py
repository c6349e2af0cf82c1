"""Rendered test films with known truth, made once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim_bench.camera import CameraConfig
from tracking_films import Film, film, ramp


@pytest.fixture(scope="session")
def films_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("films")


@pytest.fixture(scope="session")
def clean_film(films_dir) -> Film:
    """1280x720, 60 fps, 5 mm/s from 0.3 s for 2.5 s, sharp exposure, MJPG quality 95."""
    t, x = ramp(5e-3, 0.3)
    return film(films_dir, "clean", CameraConfig(exposure_s=0.0), t, x, 0.3, 2.5)


@pytest.fixture(scope="session")
def degraded_film(films_dir) -> Film:
    """1280x720, 60 fps, noise + motion blur + flicker + MJPG quality 75."""
    t, x = ramp(5e-3, 0.3)
    cfg = CameraConfig(noise_sigma=4.0, flicker_amplitude=0.08, seed=3)
    return film(films_dir, "degraded", cfg, t, x, 0.3, 1.0, quality=75)

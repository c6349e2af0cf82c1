"""A live film tracks, records and hands on every frame as it comes, and keeps none."""

import threading
import tracemalloc

import numpy as np
import pytest

from rig.engine.film import FilmFailed, LiveFilm
from rig.ports.analysis import LivePosition
from rig.ports.rig import Frame


class CountingSession:
    def __init__(self, fail_at: int | None = None):
        self.times, self.fail_at = [], fail_at

    @property
    def frames(self) -> int:
        return len(self.times)

    def add(self, image, t_host):
        if len(self.times) == self.fail_at:
            raise ValueError("no capsule in this frame")
        self.times.append(t_host)
        return LivePosition(len(self.times) - 1, t_host, 1e-4 * t_host, 0.0, 1e-5, 1.0, 1.0, 0.9, False)


def test_every_frame_is_tracked_recorded_and_handed_on_in_order():
    recorded, seen = [], []
    film = LiveFilm(CountingSession(), fps=100.0, record_image=lambda image, t: recorded.append(t),
                    listeners=[seen.append])
    for k in range(250):
        film.offer(Frame(np.zeros((4, 4, 3), np.uint8), k / 100.0))
    session = film.close()
    assert session.times == recorded == [k / 100.0 for k in range(250)] and film.frames == 250
    assert [p.frame for p in seen] == list(range(250))


def test_a_frame_that_cannot_be_tracked_fails_the_film_and_frees_the_camera():
    film = LiveFilm(CountingSession(fail_at=5), fps=100.0, record_image=lambda image, t: None)
    for k in range(20):
        film.offer(Frame(np.zeros((4, 4, 3), np.uint8), float(k)))
    with pytest.raises(FilmFailed, match="no capsule in this frame"):
        film.close()
    with pytest.raises(FilmFailed):
        film.check()


def test_memory_stays_flat_over_a_long_film_of_large_frames():
    """600 frames of 1280x720 would be 1.7 GB kept; the film holds at most its queue."""
    release = threading.Event()
    film = LiveFilm(CountingSession(), fps=10.0, record_image=lambda image, t: release.wait(0))
    tracemalloc.start()
    try:
        for k in range(600):
            film.offer(Frame(np.full((720, 1280, 3), k % 255, np.uint8), k / 60.0))
        film.close()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    frame_bytes = 720 * 1280 * 3
    assert film.frames == 600 and peak < (2 * film._queue.maxsize + 4) * frame_bytes


def test_the_sliding_velocity_is_the_slope_over_its_span():
    from rig.engine.film import SlidingVelocity

    v = SlidingVelocity(1.0)
    assert np.isnan(v.value())
    for k in range(300):
        t = k / 60.0
        v.add(t, (2e-3 if t < 3.0 else 5e-3) * t)
    assert v.value() == pytest.approx(5e-3, rel=1e-9)

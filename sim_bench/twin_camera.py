"""The twin's camera: films the world live, as a camera films the bench.

Between :meth:`TwinCamera.start` and :meth:`TwinCamera.stop` a thread renders frame
``k`` at host time ``t_start + k / fps`` once its exposure has ended and the world (and
the instruments' recorded output it integrates) has reached that time, so every frame
shows what the instruments actually did; it is delivered ``LATENCY_S`` after the end of
its exposure (a camera's read-out and transfer, during which the twin renders), or as
soon as it is rendered if that takes longer. If rendering falls behind real time the
frames keep their exact timestamps and :meth:`stop` waits for the last of them. Given a ``sink``, each frame goes
to it as it is rendered instead of being kept, and the camera films live as a bench
camera does: when rendering falls more than ``LIVE_BUFFER_FRAMES`` behind real time (a
busy computer), the frames it cannot deliver in time are dropped (:attr:`TwinCamera.dropped`)
so that what it delivers stays current.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Sequence

import numpy as np

from sim_bench.camera import SyntheticCamera, Trajectory
from sim_bench.world import World

LATENCY_S = 0.01
"""From the end of a frame's exposure to its delivery [s]."""
LIVE_BUFFER_FRAMES = 4


class TwinCamera:
    """A camera over a :class:`World`; frames are ``(BGR image, host time [s])``.

    ``occlusions`` lists intervals ``(start, end)`` [s after filming starts] during which
    something covers the capsule, in every film.
    """

    def __init__(self, camera: SyntheticCamera, world: World, sync: Callable[[np.ndarray], np.ndarray],
                 occlusions: Sequence[tuple[float, float]] = ()):
        self.renderer = camera
        self.world = world
        self.fps = camera.config.fps
        self._trajectory = Trajectory.from_functions(world.capsule_position, sync)
        self.occlusions = [(float(a), float(b)) for a, b in occlusions]
        self._thread: threading.Thread | None = None
        self._stop_at: float | None = None
        self._frames: list[tuple[np.ndarray, float]] = []
        self._sink: Callable[[tuple[np.ndarray, float]], None] | None = None
        self.dropped = 0
        self._error: BaseException | None = None
        self._lock = threading.Lock()
        self._film_start: float | None = None

    def start(self, sink: Callable[[tuple[np.ndarray, float]], None] | None = None) -> None:
        """Begin filming now; frames to ``sink(frame)`` as they are rendered, if given."""
        if self._thread is not None:
            raise RuntimeError("the twin camera is already filming")
        self._frames, self._sink, self.dropped = [], sink, 0
        self._error = None
        self._stop_at = None
        with self._lock:
            self._film_start = time.monotonic()
        self._thread = threading.Thread(target=self._film, args=(self._film_start,), name="twin-camera", daemon=True)
        self._thread.start()

    def stop(self) -> list[tuple[np.ndarray, float]]:
        """Stop filming now; every frame up to now, in time order (none with a sink)."""
        if self._thread is None:
            return []
        with self._lock:
            self._stop_at = time.monotonic()
        self._thread.join()
        self._thread = None
        if self._error is not None:
            raise RuntimeError(f"the twin camera failed: {self._error}") from self._error
        return list(self._frames)

    def close(self) -> None:
        self.stop()

    def camera_time(self, t_host: float) -> tuple[float, str] | None:
        """The film's own clock at the frame stamped ``t_host`` [s, host]: frame index over
        frame rate [s] since filming started, clock ``stream`` (None for a time no frame of
        the current film has)."""
        with self._lock:
            start = self._film_start
        if start is None:
            return None
        index = round((t_host - start) * self.fps)
        if index < 0 or start + index / self.fps != t_host:
            return None
        return index / self.fps, "stream"

    def _film(self, t_start: float) -> None:
        half_exposure = self.renderer.config.exposure / 2
        k = 0
        try:
            while True:
                t = t_start + k / self.fps
                with self._lock:
                    stop_at = self._stop_at
                if stop_at is not None and t > stop_at:
                    return
                now = time.monotonic()
                wait = t + half_exposure - now
                if wait > 0:
                    time.sleep(min(wait, 0.05))
                    continue
                if self._sink is not None and -wait > LIVE_BUFFER_FRAMES / self.fps + LATENCY_S:
                    due = int((now - half_exposure - LATENCY_S - t_start) * self.fps)
                    self.dropped += due - k
                    k = due
                    continue
                hidden = any(a <= t - t_start <= b for a, b in self.occlusions)
                image, _ = self.renderer.render(t, self._trajectory, occluded=hidden, index=k)
                early = t + half_exposure + LATENCY_S - time.monotonic()
                if early > 0:
                    time.sleep(early)
                if self._sink is not None:
                    self._sink((image, t))
                else:
                    self._frames.append((image, t))
                k += 1
        except BaseException as error:
            self._error = error


def level_at(trace: list[tuple[float, int]], times: np.ndarray) -> np.ndarray:
    """Level of a pin trace ``[(t, level), ...]`` at ``times`` [s] (low before the first entry)."""
    times = np.asarray(times, dtype=float)
    if not trace:
        return np.zeros(times.shape, dtype=bool)
    t = np.array([e[0] for e in trace])
    levels = np.array([e[1] for e in trace], dtype=bool)
    index = np.searchsorted(t, times, side="right") - 1
    return np.where(index >= 0, levels[np.clip(index, 0, None)], False)

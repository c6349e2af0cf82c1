"""Filming a trial live: each frame tracked, recorded and handed on as the camera delivers it.

The camera's thread only queues frames; one thread of the film tracks each (a
:class:`~rig.ports.analysis.TrackingSession`), writes it to the recording and passes its
position to the listeners (the live display, a controller), then lets the frame go, so
memory stays flat however long the trial. If tracking and recording fall behind, the
queue holds up to ``QUEUE_S`` of frames before the camera waits.
"""

from __future__ import annotations

import math
import queue
import threading
from collections import deque
from typing import Callable

from rig.ports.analysis import LivePosition, TrackingSession
from rig.ports.rig import Frame

QUEUE_S = 2.0
"""Frames the film holds while tracking catches up [s of film]."""
_END = object()


class FilmFailed(RuntimeError):
    """Tracking or recording a frame failed, or the film could not keep up."""


class LiveFilm:
    """The sink a camera films into (:meth:`offer`), and the session that tracked it.

    ``record_image(image, t_host)`` writes one frame to the recording; each listener gets
    every frame's :class:`LivePosition` on the film's thread, in frame order.
    """

    def __init__(self, session: TrackingSession, fps: float, record_image: Callable[[object, float], None],
                 listeners: list[Callable[[LivePosition], None]] | None = None):
        self.session = session
        self._record_image = record_image
        self._listeners = list(listeners or [])
        self._queue: queue.Queue = queue.Queue(maxsize=max(8, int(QUEUE_S * fps)))
        self._error: BaseException | None = None
        self._closed = False
        self.frames = 0
        self._thread = threading.Thread(target=self._run, name="live-film", daemon=True)
        self._thread.start()

    def add_listener(self, listener: Callable[[LivePosition], None]) -> None:
        """Also hand each later frame's position to ``listener``."""
        self._listeners.append(listener)

    def offer(self, frame: Frame) -> None:
        """Take one frame from the camera (its thread); waits while the queue is full."""
        if self._error is not None or self._closed:
            return
        try:
            self._queue.put(frame, timeout=QUEUE_S)
        except queue.Full:
            self._error = FilmFailed(f"tracking fell {QUEUE_S:.0f} s of film behind the camera")

    def check(self) -> None:
        """Raise :class:`FilmFailed` now if a frame could not be tracked or recorded."""
        if self._error is not None:
            raise FilmFailed(f"{type(self._error).__name__}: {self._error}") from self._error

    def close(self, timeout_s: float = 30.0) -> TrackingSession:
        """Track what is queued, stop the thread, and give the session; raises
        :class:`FilmFailed` when a frame could not be tracked or recorded."""
        if not self._closed:
            self._closed = True
            self._queue.put(_END)
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise FilmFailed(f"tracking did not finish the queued frames within {timeout_s:.0f} s")
        self.check()
        return self.session

    def _run(self) -> None:
        while True:
            frame = self._queue.get()
            if frame is _END:
                return
            if self._error is not None:
                continue
            try:
                image, t = frame
                position = self.session.add(image, t)
                self._record_image(image, t)
                self.frames += 1
                for listener in self._listeners:
                    listener(position)
            except BaseException as error:
                self._error = error


class SlidingVelocity:
    """The least-squares slope of position against time over the last ``span_s`` [s]."""

    def __init__(self, span_s: float):
        self.span_s = span_s
        self._points: deque[tuple[float, float]] = deque()

    def add(self, t_s: float, x_m: float) -> None:
        """One tracked position ``x_m`` [m] at ``t_s`` [s]."""
        self._points.append((t_s, x_m))
        while self._points and self._points[0][0] < t_s - self.span_s:
            self._points.popleft()

    def value(self) -> float:
        """Velocity [m/s]; NaN with fewer than three positions."""
        n = len(self._points)
        if n < 3:
            return math.nan
        t_mean = sum(t for t, _ in self._points) / n
        x_mean = sum(x for _, x in self._points) / n
        stt = sum((t - t_mean) ** 2 for t, _ in self._points)
        return sum((t - t_mean) * (x - x_mean) for t, x in self._points) / stt if stt > 0 else math.nan

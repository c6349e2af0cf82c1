"""Filming a trial live: each frame tracked, recorded and handed on as the camera delivers it.

The camera's thread only queues frames; one thread of the film tracks each (a
:class:`~rig.ports.analysis.TrackingSession`) and passes its position to the listeners
(the live display, a controller), another writes it to the recording, then the frame is
let go, so memory stays flat however long the trial. If tracking or recording falls
behind, each queue holds up to ``QUEUE_S`` of frames before the camera waits.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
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

    Each frame is tracked and its :class:`LivePosition` (with ``arrived_host``, when the
    frame reached :meth:`offer`) handed to every listener, in frame order, on the tracking
    thread; then ``record_image(image, t_host)`` writes it to the recording on a thread of
    its own, so encoding a frame never delays the answer to the next.
    """

    def __init__(self, session: TrackingSession, fps: float, record_image: Callable[[object, float], None],
                 listeners: list[Callable[[LivePosition], None]] | None = None):
        self.session = session
        self._record_image = record_image
        self._listeners = list(listeners or [])
        size = max(8, int(QUEUE_S * fps))
        self._queue: queue.Queue = queue.Queue(maxsize=size)
        self._to_record: queue.Queue = queue.Queue(maxsize=size)
        self._error: BaseException | None = None
        self._closed = False
        self.frames = 0
        self._threads = [threading.Thread(target=self._track, name="live-film", daemon=True),
                         threading.Thread(target=self._record, name="live-film-recorder", daemon=True)]
        for thread in self._threads:
            thread.start()

    def offer(self, frame: Frame) -> None:
        """Take one frame from the camera (its thread); waits while the queue is full."""
        if self._error is not None or self._closed:
            return
        try:
            self._queue.put((frame, time.monotonic()), timeout=QUEUE_S)
        except queue.Full:
            self._error = FilmFailed(f"tracking fell {QUEUE_S:.0f} s of film behind the camera")

    def check(self) -> None:
        """Raise :class:`FilmFailed` now if a frame could not be tracked or recorded."""
        if self._error is not None:
            raise FilmFailed(f"{type(self._error).__name__}: {self._error}") from self._error

    def close(self, timeout_s: float = 30.0) -> TrackingSession:
        """Track and record what is queued, stop the threads, and give the session; raises
        :class:`FilmFailed` when a frame could not be tracked or recorded."""
        if not self._closed:
            self._closed = True
            self._queue.put(_END)
            deadline = time.monotonic() + timeout_s
            for thread in self._threads:
                thread.join(max(0.0, deadline - time.monotonic()))
                if thread.is_alive():
                    raise FilmFailed(f"the film did not finish its queued frames within {timeout_s:.0f} s")
        self.check()
        return self.session

    def _track(self) -> None:
        try:
            while True:
                item = self._queue.get()
                if item is _END:
                    return
                if self._error is not None:
                    continue
                (image, t), arrived = item
                try:
                    position = dataclasses.replace(self.session.add(image, t), arrived_host=arrived)
                    self.frames += 1
                    for listener in self._listeners:
                        listener(position)
                except BaseException as error:
                    self._error = error
                    continue
                self._to_record.put((image, t))
        finally:
            self._to_record.put(_END)

    def _record(self) -> None:
        while True:
            item = self._to_record.get()
            if item is _END:
                return
            if self._error is not None:
                continue
            try:
                self._record_image(*item)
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

"""The bench camera: OpenCV ``VideoCapture`` (device index, file or URL) yielding timestamped frames."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Callable

import cv2

from rig.ports.rig import Frame


class CameraError(RuntimeError):
    """The camera cannot be opened or stopped delivering frames."""


class OpenCvCamera:
    """Grabs frames on a thread between :meth:`start` and :meth:`stop`.

    Each frame is stamped with the host's monotonic clock when it was read [s]; the
    tracker aligns video time with the excitation through the sync LED. A video file as
    the source plays at its own frame rate, as a camera would deliver it. With a ``sink``
    (:meth:`start`) each frame goes to it as it is read and is not kept.
    """

    def __init__(self, source: int | str, fps: float | None = None, width: int | None = None, height: int | None = None):
        self.source = source
        self._capture = cv2.VideoCapture(source)
        if not self._capture.isOpened():
            raise CameraError(f"camera source {source!r} cannot be opened")
        for prop, value in ((cv2.CAP_PROP_FPS, fps), (cv2.CAP_PROP_FRAME_WIDTH, width), (cv2.CAP_PROP_FRAME_HEIGHT, height)):
            if value:
                self._capture.set(prop, value)
        self.fps = float(self._capture.get(cv2.CAP_PROP_FPS) or fps or 30.0)
        self._frames: list[Frame] = []
        self._sink: Callable[[Frame], None] | None = None
        self._taken = 0
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: str | None = None
        self._paced = isinstance(source, str) and Path(source).is_file()

    def start(self, sink: Callable[[Frame], None] | None = None) -> None:
        self._frames, self._sink, self._taken = [], sink, 0
        self._error = None
        self._running.set()
        self._thread = threading.Thread(target=self._grab, name="camera", daemon=True)
        self._thread.start()

    def stop(self) -> list[Frame]:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        if self._error:
            raise CameraError(self._error)
        return list(self._frames)

    def close(self) -> None:
        self.stop()
        self._capture.release()

    def _grab(self) -> None:
        started = time.monotonic()
        while self._running.is_set():
            if self._paced:
                time.sleep(max(0.0, started + self._taken / self.fps - time.monotonic()))
            ok, image = self._capture.read()
            now = time.monotonic()
            if not ok:
                self._error = f"camera {self.source!r} stopped delivering frames after {self._taken}"
                return
            self._taken += 1
            if self._sink is not None:
                self._sink(Frame(image, now))
            else:
                self._frames.append(Frame(image, now))

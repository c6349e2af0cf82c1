"""The bench camera: OpenCV ``VideoCapture`` (device index, file or URL) yielding timestamped frames."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2

from rig.ports.rig import Frame

log = logging.getLogger(__name__)

BACKENDS: dict[str, int] = {
    "any": cv2.CAP_ANY,
    "v4l2": cv2.CAP_V4L2,
    "gstreamer": cv2.CAP_GSTREAMER,
    "ffmpeg": cv2.CAP_FFMPEG,
    "dshow": cv2.CAP_DSHOW,
    "msmf": cv2.CAP_MSMF,
    "avfoundation": cv2.CAP_AVFOUNDATION,
}
"""OpenCV capture APIs by the name the rig configuration gives them (``[camera] backend``)."""

STAMPS_KEPT = 8192
"""Frames whose camera timestamp is kept for :meth:`OpenCvCamera.camera_time` [frames]."""

RELATIVE_TOLERANCE = 1e-4
"""A setting read back within this fraction of the one asked counts as applied [-]."""

V4L2_MANUAL_EXPOSURE = 1
"""``V4L2_EXPOSURE_MANUAL``, the value of ``CAP_PROP_AUTO_EXPOSURE`` that switches auto exposure off under V4L2."""


class CameraError(RuntimeError):
    """The camera cannot be opened or stopped delivering frames."""


def fourcc_text(code: float) -> str:
    """The four characters of ``CAP_PROP_FOURCC``'s value ('' for none)."""
    raw = int(code) & 0xFFFFFFFF
    return "" if raw == 0 else raw.to_bytes(4, "little").decode("latin-1")


def _fourcc_code(text: str) -> int:
    return cv2.VideoWriter_fourcc(*text)


@dataclass(frozen=True)
class _Setting:
    """One capture property to set: its name in the configuration, the OpenCV property,
    the value asked (in the configuration's unit) and the conversions to and from the driver's."""

    name: str
    prop: int
    asked: float | str
    to_driver: Callable = float
    from_driver: Callable = float

    def matches(self, got: float | str) -> bool:
        if isinstance(self.asked, str):
            return self.asked == got
        return math.isclose(self.asked, got, rel_tol=RELATIVE_TOLERANCE)


def _exposure_units(backend: str) -> tuple[Callable[[float], float], Callable[[float], float]] | None:
    """Exposure [ms] to the backend's ``CAP_PROP_EXPOSURE`` and back; None where its unit is not known.

    V4L2 takes ``exposure_time_absolute`` in steps of 100 µs; DirectShow and Media Foundation
    take log2 of the exposure time in seconds."""
    if backend == "V4L2":
        return (lambda ms: ms * 10.0), (lambda value: value / 10.0)
    if backend in ("DSHOW", "MSMF"):
        return (lambda ms: math.log2(ms * 1e-3)), (lambda value: 2.0 ** value * 1e3)
    return None


class OpenCvCamera:
    """Grabs frames on a thread between :meth:`start` and :meth:`stop`.

    Each frame is stamped with the host's monotonic clock when it was read [s]; the
    tracker aligns video time with the excitation through the sync LED. The camera's own
    timestamp of each frame (``CAP_PROP_POS_MSEC``) is kept beside it for
    :meth:`camera_time`: under V4L2 that is the driver's buffer timestamp (Linux's
    monotonic clock, the one ``time.monotonic`` reads, clock ``v4l2_buffer``); under the
    other backends the frame's position in the stream (clock ``stream``). A video file as
    the source plays at its own frame rate, as a camera would deliver it. With a ``sink``
    (:meth:`start`) each frame goes to it as it is read and is not kept.

    ``backend`` is a key of :data:`BACKENDS`. ``fourcc`` (four characters), ``width`` and
    ``height`` [px], ``fps`` [1/s], ``exposure_ms`` [ms, manual exposure] and ``gain``
    (the driver's unit) are applied in that order with ``VideoCapture.set`` and then read
    back; one the driver ignored or rounded is logged as a warning naming it, asked and
    got. :attr:`settings` holds what was read back, by those names.
    """

    def __init__(self, source: int | str, fps: float | None = None, width: int | None = None, height: int | None = None,
                 *, backend: str = "any", fourcc: str | None = None, exposure_ms: float | None = None,
                 gain: float | None = None):
        if backend not in BACKENDS:
            raise ValueError(f"camera backend {backend!r} is not an OpenCV capture API; allowed: {', '.join(BACKENDS)}")
        self.source = source
        self._capture = cv2.VideoCapture(source, BACKENDS[backend])
        if not self._capture.isOpened():
            raise CameraError(f"camera source {source!r} cannot be opened with the {backend} backend")
        self.backend = self._capture.getBackendName()
        self.settings = self._apply(fourcc, width, height, fps, exposure_ms, gain)
        self.fps = float(self._capture.get(cv2.CAP_PROP_FPS) or fps or 30.0)
        self.clock = "v4l2_buffer" if self.backend == "V4L2" else "stream"
        self._frames: list[Frame] = []
        self._sink: Callable[[Frame], None] | None = None
        self._taken = 0
        self._stamps: OrderedDict[float, float] = OrderedDict()
        self._stamps_lock = threading.Lock()
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: str | None = None
        self._paced = isinstance(source, str) and Path(source).is_file()

    def _apply(self, fourcc: str | None, width: int | None, height: int | None, fps: float | None,
               exposure_ms: float | None, gain: float | None) -> dict[str, float | str | None]:
        """Set what is asked, then read every one of them back; warn where they differ."""
        asks = [] if fourcc is None else [_Setting("fourcc", cv2.CAP_PROP_FOURCC, fourcc, _fourcc_code, fourcc_text)]
        asks += [_Setting(name, prop, value) for name, prop, value in (
            ("width", cv2.CAP_PROP_FRAME_WIDTH, width), ("height", cv2.CAP_PROP_FRAME_HEIGHT, height),
            ("fps", cv2.CAP_PROP_FPS, fps)) if value is not None]
        settings: dict[str, float | str | None] = {}
        if exposure_ms is not None:
            units = _exposure_units(self.backend)
            if units is None:
                settings["exposure_ms"] = None
                log.warning("camera exposure_ms: asked %g ms, not applied: the %s backend takes no exposure in a known "
                            "unit (v4l2, dshow and msmf do)", exposure_ms, self.backend)
            else:
                if self.backend == "V4L2":
                    asks.append(_Setting("auto_exposure", cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_MANUAL_EXPOSURE))
                asks.append(_Setting("exposure_ms", cv2.CAP_PROP_EXPOSURE, exposure_ms, *units))
        if gain is not None:
            asks.append(_Setting("gain", cv2.CAP_PROP_GAIN, gain))
        accepted = {ask.name: self._capture.set(ask.prop, ask.to_driver(ask.asked)) for ask in asks}
        for ask in asks:
            got = ask.from_driver(self._capture.get(ask.prop))
            settings[ask.name] = got
            if not ask.matches(got):
                log.warning("camera %s: asked %s, got %s (the %s backend %s it)", ask.name, ask.asked, got, self.backend,
                            "rounded or limited" if accepted[ask.name] else "ignored")
        return settings

    def start(self, sink: Callable[[Frame], None] | None = None) -> None:
        self._frames, self._sink, self._taken = [], sink, 0
        with self._stamps_lock:
            self._stamps.clear()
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

    def camera_time(self, t_host: float) -> tuple[float, str] | None:
        """The camera's own timestamp [s] of the frame stamped ``t_host`` [s, host] and its
        clock (``v4l2_buffer`` or ``stream``), for the last :data:`STAMPS_KEPT` frames of
        the current film; None when the backend gave none."""
        with self._stamps_lock:
            t_camera = self._stamps.get(t_host)
        return None if t_camera is None else (t_camera, self.clock)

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
            position_ms = self._capture.get(cv2.CAP_PROP_POS_MSEC)
            if math.isfinite(position_ms) and position_ms >= 0:
                with self._stamps_lock:
                    self._stamps[now] = position_ms * 1e-3
                    if len(self._stamps) > STAMPS_KEPT:
                        self._stamps.popitem(last=False)
            self._taken += 1
            if self._sink is not None:
                self._sink(Frame(image, now))
            else:
                self._frames.append(Frame(image, now))

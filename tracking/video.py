"""Frames with timestamps from a video file (OpenCV) or from any iterator."""

from __future__ import annotations

import contextlib
import queue
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import cv2
import numpy as np

from .errors import TrackingError

_PREFETCH_BYTES = 128 * 2**20
"""decoded frames held ahead of the tracker at most [bytes]: enough to keep decoding while
the first frame's markers, scale and capsule are worked out"""
_PREFETCH_MIN = 8
# The decoder's luma plane must match the grey of the colour frame this closely
# (correlation over a coarse grid) to be used instead of it.
_LUMA_MIN_CORRELATION = 0.99


@dataclass
class VideoInfo:
    """What the container says, and what reading it found."""

    source: str
    fps: float | None
    frame_count: int | None
    width: int
    height: int
    warnings: list[str] = field(default_factory=list)


class VideoFile:
    """A video file read frame by frame; timestamps are ``k / fps`` from the container.

    The container's frame count is checked against the frames actually decoded, and
    its per-frame clock (``CAP_PROP_POS_MSEC``) against ``k / fps``; disagreements are
    recorded in ``info.warnings``.

    With ``luma`` the frames are the decoder's luma plane (2-D uint8: brightness,
    full range for MJPG, 16..235 for MPEG-4, an affine function of the BGR frame's
    grey), which skips the colour conversion; ``first_bgr`` still holds the first
    frame in colour. Where the backend cannot hand out the luma plane (a packed or
    RGB codec), ``luma`` turns False and the frames are BGR.
    """

    def __init__(self, path: str | Path, luma: bool = False):
        self.path = Path(path)
        if not self.path.is_file():
            raise TrackingError(f"video {str(self.path)!r} does not exist")
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise TrackingError(f"video {str(self.path)!r} cannot be opened by OpenCV (unknown or damaged format)")
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if not np.isfinite(fps) or fps <= 0:
            cap.release()
            raise TrackingError(f"video {str(self.path)!r} has no frame rate in its container (fps={fps})")
        self._cap = cap
        self.info = VideoInfo(str(self.path), fps, count if count > 0 else None,
                              int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        self.first_bgr: np.ndarray | None = None
        self.luma = False
        self._pending: tuple[np.ndarray, float] | None = None
        if luma:
            self._open_luma()

    def _open_luma(self) -> None:
        """Read the first frame in colour, then switch to a second capture that hands
        out the luma plane, if it does and the plane is the colour frame's brightness."""
        ok, first = self._cap.read()
        if not ok:
            return
        self.first_bgr = first
        self._pending = (first, self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1e3)
        plain = cv2.VideoCapture(str(self.path))
        with _quiet_opencv():
            ok = plain.set(cv2.CAP_PROP_CONVERT_RGB, 0) and plain.get(cv2.CAP_PROP_CONVERT_RGB) == 0
            ok, plane = plain.read() if ok else (False, None)
        if not ok or not _is_luma_of(plane, first):
            plain.release()
            return
        self._cap.release()
        self._cap, self.luma = plain, True
        self._pending = (plane, plain.get(cv2.CAP_PROP_POS_MSEC) / 1e3)

    @staticmethod
    def _put(out: queue.Queue, item, stop: threading.Event) -> bool:
        while not stop.is_set():
            try:
                out.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _decode(self, out: queue.Queue, stop: threading.Event) -> None:
        """Reader thread: (frame, container time) pairs into ``out``, then None; quits
        as soon as ``stop`` is set (the consumer went away)."""
        cap = self._cap
        with _quiet_opencv() if self.luma else contextlib.nullcontext():
            self._read_all(cap, out, stop)

    def _read_all(self, cap: cv2.VideoCapture, out: queue.Queue, stop: threading.Event) -> None:
        try:
            if self._pending is not None and not self._put(out, self._pending, stop):
                return
            while not stop.is_set():
                ok, frame = cap.read()
                if not ok or not self._put(out, (frame, cap.get(cv2.CAP_PROP_POS_MSEC) / 1e3), stop):
                    break
        finally:
            cap.release()
            self._put(out, None, stop)

    def __iter__(self) -> Iterator[tuple[np.ndarray, float]]:
        """Frames in order with timestamps ``k / fps``; decoding runs ahead in a thread
        (OpenCV releases the GIL) by up to ``_PREFETCH_BYTES`` of frames, so decoding goes
        on while the first frame is worked out and then overlaps the tracking."""
        fps = self.info.fps
        channels = 1 if self.luma else 3
        depth = max(_PREFETCH_MIN, _PREFETCH_BYTES // max(self.info.width * self.info.height * channels, 1))
        frames: queue.Queue = queue.Queue(maxsize=depth)
        stop = threading.Event()
        reader = threading.Thread(target=self._decode, args=(frames, stop), daemon=True)
        reader.start()
        k = 0
        worst = 0.0
        try:
            while (item := frames.get()) is not None:
                frame, pos = item
                t = k / fps
                if k > 0 and pos > 0:
                    worst = max(worst, abs(pos - t))
                yield frame, t
                k += 1
        finally:
            stop.set()
            reader.join()
        if k == 0:
            raise TrackingError(f"video {self.info.source!r} contains no decodable frame")
        if self.info.frame_count is not None and self.info.frame_count != k:
            self.info.warnings.append(
                f"container says {self.info.frame_count} frames, {k} decoded; timestamps follow the decoded frames"
            )
        if worst > 0.5 / fps:
            self.info.warnings.append(
                f"container clock departs from k/fps by up to {worst * 1e3:.1f} ms (variable frame rate?)"
            )
        self.info.frame_count = k


_quiet_lock = threading.Lock()
_quiet_users = 0
_quiet_saved_level = 0


@contextlib.contextmanager
def _quiet_opencv():
    """OpenCV logs errors only while any luma stream is read (the level is global, so
    the first reader saves it and the last one restores it): reading the luma plane
    it warns that it hands out the first plane of a format it does not convert,
    which is what we want."""
    global _quiet_users, _quiet_saved_level
    with _quiet_lock:
        if _quiet_users == 0:
            _quiet_saved_level = cv2.utils.logging.getLogLevel()
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        _quiet_users += 1
    try:
        yield
    finally:
        with _quiet_lock:
            _quiet_users -= 1
            if _quiet_users == 0:
                cv2.utils.logging.setLogLevel(_quiet_saved_level)


def _is_luma_of(plane: np.ndarray | None, bgr: np.ndarray) -> bool:
    """Whether ``plane`` is a single-channel 8-bit image of ``bgr``'s brightness."""
    if plane is None or plane.dtype != np.uint8 or plane.shape != bgr.shape[:2]:
        return False
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)[::8, ::8].ravel().astype(np.float64)
    y = plane[::8, ::8].ravel().astype(np.float64)
    if grey.std() == 0 or y.std() == 0:
        return bool(grey.std() == y.std())
    return float(np.corrcoef(grey, y)[0, 1]) >= _LUMA_MIN_CORRELATION


def frame_source(source, luma: bool = False) -> tuple[Iterable[tuple[np.ndarray, float]], VideoInfo | None]:
    """A video path, or an iterable of ``(BGR frame, timestamp_s)`` pairs, as frames
    (a path with ``luma``: see :class:`VideoFile`)."""
    if isinstance(source, (str, Path)):
        video = VideoFile(source, luma)
        return video, video.info
    if not hasattr(source, "__iter__"):
        raise TrackingError(f"source must be a video path or an iterable of (frame, timestamp_s), got {type(source).__name__}")
    return source, None

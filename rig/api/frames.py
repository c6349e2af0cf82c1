"""The latest camera frame, kept for the operator console as the camera delivers it."""

from __future__ import annotations

import threading

import cv2
import numpy as np

JPEG_QUALITY = 80
MARK_COLOUR = (40, 220, 255)


class FrameTap:
    """Wraps a rig camera: passes every call through and keeps the last frame it delivered.

    Filming into a sink (live), the kept frame is the latest one taken; otherwise the
    camera hands its frames over when filming stops and the kept frame is the last of the
    latest trial. The latest tracked position is given with :meth:`mark` and drawn on it.
    """

    def __init__(self, camera) -> None:
        self.inner = camera
        self._lock = threading.Lock()
        self._image: np.ndarray | None = None
        self._position: dict | None = None

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def start(self, sink=None):
        """Start the inner camera; with a ``sink``, keep each frame as it passes to it."""
        if sink is None:
            return self.inner.start()

        def keep(frame):
            with self._lock:
                self._image = frame[0]
            sink(frame)

        return self.inner.start(keep)

    def stop(self):
        """Stop the inner camera, keep the last of the frames it hands over, and return them all."""
        frames = self.inner.stop()
        if frames:
            last = frames[-1]
            image = last[0] if isinstance(last, tuple) else last.image
            with self._lock:
                self._image, self._position = image, None
        return frames

    def mark(self, position: dict) -> None:
        """The tracked position in the kept frame (``x_px``, ``y_px``, ``x_mm``, ``t_s``, ``trial``)."""
        with self._lock:
            self._position = dict(position)

    def latest_jpeg(self) -> bytes | None:
        """The kept frame as JPEG, with the tracked position marked when it is known:
        ``x_px``/``y_px`` as a cross-hair, ``trial``, ``x_mm``, ``t_s`` as a caption."""
        with self._lock:
            image = None if self._image is None else self._image.copy()
            position = self._position
        if image is None:
            return None
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        if position:
            _mark(image, position)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        return jpeg.tobytes() if ok else None


def _mark(image: np.ndarray, position: dict) -> None:
    x_px, y_px = position.get("x_px"), position.get("y_px")
    if x_px is not None and y_px is not None:
        centre = (int(round(x_px)), int(round(y_px)))
        cv2.drawMarker(image, centre, MARK_COLOUR, cv2.MARKER_CROSS, 28, 2, cv2.LINE_AA)
        cv2.circle(image, centre, 16, MARK_COLOUR, 2, cv2.LINE_AA)
    parts = []
    if position.get("trial") is not None:
        parts.append(f"trial {position['trial']}")
    if position.get("x_mm") is not None:
        parts.append(f"x = {position['x_mm']:.2f} mm")
    if position.get("t_s") is not None:
        parts.append(f"t = {position['t_s']:.2f} s")
    if parts:
        text = "   ".join(parts)
        (width, height), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.55, 1)
        baseline = image.shape[0] - 10
        cv2.rectangle(image, (4, baseline - height - 8), (16 + width, baseline + 6), (0, 0, 0), cv2.FILLED)
        cv2.putText(image, text, (10, baseline), cv2.FONT_HERSHEY_SIMPLEX, 0.55, MARK_COLOUR, 1, cv2.LINE_AA)

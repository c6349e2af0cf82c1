"""Frames with timestamps from a video file (OpenCV) or from any iterator."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import cv2
import numpy as np

from .errors import TrackingError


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
    """

    def __init__(self, path: str | Path):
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

    def __iter__(self) -> Iterator[tuple[np.ndarray, float]]:
        cap, fps = self._cap, self.info.fps
        k = 0
        worst = 0.0
        try:
            while True:
                ok, frame = cap.read()
                if not ok:
                    break
                t = k / fps
                pos = cap.get(cv2.CAP_PROP_POS_MSEC) / 1e3
                if k > 0 and pos > 0:
                    worst = max(worst, abs(pos - t))
                yield frame, t
                k += 1
        finally:
            cap.release()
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


def frame_source(source) -> tuple[Iterable[tuple[np.ndarray, float]], VideoInfo | None]:
    """A video path, or an iterable of ``(BGR frame, timestamp_s)`` pairs, as frames."""
    if isinstance(source, (str, Path)):
        video = VideoFile(source)
        return video, video.info
    if not hasattr(source, "__iter__"):
        raise TrackingError(f"source must be a video path or an iterable of (frame, timestamp_s), got {type(source).__name__}")
    return source, None

"""Each trial's film, from the recording's ``/camera/image`` JPEGs, as a video file.

A frame belongs to the trial whose ``/trial/spec`` it follows (up to the next one); the
video plays at the recorded frame rate (the trial's frames over the time they span). MJPG
in ``.avi`` by default; FFV1 (lossless) in ``.mkv`` when OpenCV's build writes it, else
MJPG with a note saying so. With the marker, the tracked capsule of each frame
(``/camera/annotations``) is drawn on it: a circle as wide as the marker, or "lost".
"""

from __future__ import annotations

import base64
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rig.data.recording import (ANNOTATIONS_TOPIC, IMAGE_TOPIC, SPEC_TOPIC, iter_messages, log_times, read_recording,
                                spans_by_trial)

CODECS = {"mjpg": ("MJPG", ".avi"), "ffv1": ("FFV1", ".mkv")}
"""codec name -> (OpenCV fourcc, file suffix)"""
SINGLE_FRAME_FPS = 1.0
"""[Hz] frame rate written for a trial filmed in a single frame"""
MARKER_BGR = (50, 230, 25)
LOST_BGR = (50, 50, 255)


@dataclass(frozen=True)
class TrialVideo:
    """One trial's video file: its path, frames written, frame rate [Hz], codec and whether
    the tracked marker is drawn."""

    trial: int
    path: Path
    frames: int
    fps: float
    codec: str
    marker: bool


@dataclass(frozen=True)
class VideoExport:
    """The videos written and what the reader should know (a codec fallen back, markers missing)."""

    videos: list[TrialVideo]
    notes: list[str]


def writable(codec: str) -> bool:
    """Whether OpenCV's build writes ``codec`` (a key of :data:`CODECS`) into its container."""
    fourcc, suffix = CODECS[codec]
    with tempfile.TemporaryDirectory() as folder:
        writer = cv2.VideoWriter(str(Path(folder) / f"probe{suffix}"), cv2.VideoWriter_fourcc(*fourcc), 10.0, (16, 16))
        opened = writer.isOpened()
        writer.release()
    return opened


def export_videos(mcap_path: str | Path, folder: str | Path, name: str, codec: str = "mjpg",
                  marker: bool = False) -> VideoExport:
    """Write ``folder/<name>_trial<NNN><suffix>`` for every trial of the recording that has
    frames (``codec`` a key of :data:`CODECS`; ``marker``: draw the tracked capsule)."""
    if codec not in CODECS:
        raise ValueError(f"unknown codec {codec!r}: one of {', '.join(CODECS)}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    notes = []
    if codec != "mjpg" and not writable(codec):
        notes.append(f"OpenCV's build cannot write {CODECS[codec][0]} ({cv2.__version__}); wrote MJPG in .avi instead")
        codec = "mjpg"
    specs = [(m.log_time, int(m.data["trial"])) for m in read_recording(mcap_path, [SPEC_TOPIC]).messages]
    videos = []
    for trial, spans in sorted(spans_by_trial(specs).items()):
        markers = _markers(mcap_path, spans) if marker else None
        if markers is not None and not markers[0].size:
            markers = None
        video = _write_trial(mcap_path, spans, folder / f"{name}_trial{trial:03d}{CODECS[codec][1]}", codec, markers)
        if video is not None:
            videos.append(TrialVideo(trial, video[0], video[1], video[2], codec, markers is not None))
    unmarked = [v.trial for v in videos if marker and not v.marker]
    if unmarked and len(unmarked) == len(videos):
        notes.append(f"the recording has no tracked positions on {ANNOTATIONS_TOPIC} (made before it had them, or "
                     "without image positions from the tracker): the videos have no marker")
    elif unmarked:
        notes.append(f"no tracked positions recorded on {ANNOTATIONS_TOPIC} for trial(s) "
                     f"{', '.join(map(str, unmarked))}: their videos have no marker")
    return VideoExport(videos, notes)


def _markers(mcap_path, spans) -> tuple[np.ndarray, list[tuple[float, float, float] | None]]:
    """The log times [ns] of the trial's annotations and, for each, the circle's centre and
    diameter [px] (None: lost)."""
    times, circles = [], []
    for message in iter_messages(mcap_path, [ANNOTATIONS_TOPIC], spans):
        times.append(message.log_time)
        first = message.data["circles"][0] if message.data["circles"] else None
        circles.append(None if first is None else (first["position"]["x"], first["position"]["y"], first["diameter"]))
    order = np.argsort(times, kind="stable")
    return np.asarray(times, dtype=np.int64)[order], [circles[k] for k in order]


def _write_trial(mcap_path, spans, path: Path, codec: str, markers) -> tuple[Path, int, float] | None:
    """Write one trial's frames; its path, frame count and frame rate [Hz], None when it has no frames."""
    frames = log_times(mcap_path, [IMAGE_TOPIC], spans)
    if not frames:
        return None
    fps = (len(frames) - 1) / ((frames[-1] - frames[0]) * 1e-9) if len(frames) > 1 and frames[-1] > frames[0] else SINGLE_FRAME_FPS
    writer = None
    written = 0
    try:
        for message in iter_messages(mcap_path, [IMAGE_TOPIC], spans):
            image = cv2.imdecode(np.frombuffer(base64.b64decode(message.data["data"]), np.uint8), cv2.IMREAD_COLOR)
            if image is None:
                continue
            if writer is None:
                height, width = image.shape[:2]
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*CODECS[codec][0]), fps, (width, height))
                if not writer.isOpened():
                    raise RuntimeError(f"OpenCV could not open {path} for {CODECS[codec][0]}")
            if markers is not None:
                _draw(image, _nearest(markers, message.log_time, 0.5e9 / fps))
            writer.write(image)
            written += 1
    finally:
        if writer is not None:
            writer.release()
    return (path, written, fps) if written else None


def _nearest(markers, t_ns: int, tolerance_ns: float):
    """The annotation logged nearest ``t_ns`` within ``tolerance_ns``; ``False`` when none is."""
    times, circles = markers
    k = int(np.searchsorted(times, t_ns))
    best = min((j for j in (k - 1, k) if 0 <= j < times.size), key=lambda j: abs(int(times[j]) - t_ns))
    return circles[best] if abs(int(times[best]) - t_ns) <= tolerance_ns else False


def _draw(image: np.ndarray, circle) -> None:
    """The marker on ``image``: a circle (centre and diameter [px]), "lost" for None, nothing for False."""
    if circle is False:
        return
    if circle is None:
        cv2.putText(image, "lost", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, LOST_BGR, 2, cv2.LINE_AA)
        return
    x, y, diameter = circle
    centre = (int(round(x)), int(round(y)))
    cv2.circle(image, centre, max(1, int(round(diameter / 2))), MARKER_BGR, 2, cv2.LINE_AA)
    cv2.circle(image, centre, 2, MARKER_BGR, -1, cv2.LINE_AA)

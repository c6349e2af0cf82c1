"""Writing synthetic films to real video files, with a ground-truth CSV beside them."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import cv2

from .render import FrameTruth, SyntheticCamera
from .trajectory import Trajectory

CODECS = {"MJPG": ".avi", "MP4V": ".mp4", "XVID": ".avi", "FFV1": ".avi"}
TRUTH_COLUMNS = ("frame", "t_s", "xc_mm", "x_px", "y_px", "sync_fraction", "occluded")


@dataclass(frozen=True)
class WrittenVideo:
    """A film on disk and what it shows."""

    path: Path
    truth_csv: Path
    fps: float
    frames: int
    truth: list[FrameTruth]


def write_truth_csv(path: str | Path, truth: Sequence[FrameTruth]) -> Path:
    """Save the per-frame truth: frame, t_s, xc_mm, x_px, y_px, sync_fraction, occluded."""
    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh)
        out.writerow(TRUTH_COLUMNS)
        for r in truth:
            out.writerow([r.index, f"{r.t_s:.9f}", f"{r.xc_m * 1e3:.9f}", f"{r.x_px:.6f}", f"{r.y_px:.6f}",
                          f"{r.sync_fraction:.6f}", int(r.occluded)])
    return path


def write_video(
    camera: SyntheticCamera,
    trajectory: Trajectory,
    path: str | Path,
    duration_s: float | None = None,
    codec: str = "MJPG",
    quality: int = 95,
    truth_csv: str | Path | None = None,
    occlusions: Sequence[tuple[float, float]] = (),
    t_start: float = 0.0,
    progress: Callable[[int], None] | None = None,
) -> WrittenVideo:
    """Film ``trajectory`` into ``path`` with OpenCV's writer.

    ``codec`` is a FourCC among :data:`CODECS` (MJPG and MP4V are lossy, FFV1 lossless);
    ``quality`` (1..100) is the JPEG quality for MJPG. The film runs ``duration_s`` [s]
    from ``t_start`` [s] (default: to the trajectory's last sample); ``occlusions`` are
    ``(t0, t1)`` intervals [s] in which something covers the capsule. ``truth_csv``
    defaults to the video path with ``.truth.csv``; ``progress(frames_written)`` is
    called after each frame.
    """
    codec = codec.upper()
    if codec not in CODECS:
        raise ValueError(f"codec={codec!r} is not one of {sorted(CODECS)}")
    if not 1 <= quality <= 100:
        raise ValueError(f"quality={quality} is outside 1..100")
    path = Path(path)
    cfg = camera.config
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec.lower() if codec == "MP4V" else codec),
                             cfg.fps, (cfg.width, cfg.height))
    if not writer.isOpened():
        raise OSError(f"cannot open {path} for writing with codec {codec}")
    if codec == "MJPG":
        writer.set(cv2.VIDEOWRITER_PROP_QUALITY, float(quality))
    truth: list[FrameTruth] = []
    try:
        for frame, row in camera.frames_with_truth(trajectory, duration_s, t_start, occlusions):
            writer.write(frame)
            truth.append(row)
            if progress is not None:
                progress(len(truth))
    finally:
        writer.release()
    csv_path = Path(truth_csv) if truth_csv is not None else path.with_suffix(".truth.csv")
    write_truth_csv(csv_path, truth)
    return WrittenVideo(path, csv_path, cfg.fps, len(truth), truth)

"""Synthetic bench camera: renders the capsule on the intestine from a trajectory Xc(t).

Use it as a camera (``SyntheticCamera.frames`` yields ``(frame, timestamp_s)``) or as a
film maker (``write_video`` writes a real video file and a ground-truth CSV).
"""

from .config import CameraConfig
from .render import FrameTruth, SyntheticCamera
from .trajectory import Trajectory
from .writer import CODECS, WrittenVideo, write_truth_csv, write_video

__all__ = [
    "CODECS",
    "CameraConfig",
    "FrameTruth",
    "SyntheticCamera",
    "Trajectory",
    "WrittenVideo",
    "write_truth_csv",
    "write_video",
]

"""Video tracking of the capsule: scale, sub-pixel position, displacement and velocity in mm.

Entry point: :func:`track_video` (a video path or ``(frame, timestamp_s)`` pairs in,
a :class:`TrackResult` of plain arrays out). Stands alone: needs only NumPy, SciPy and
OpenCV.
"""

from .errors import TrackingError
from .kinematics import average_velocity, velocity
from .geometry import PlaneGeometry, load_camera_model
from .markers import detect_markers
from .pipeline import build_geometry, track_video
from .result import TrackResult

__all__ = [
    "PlaneGeometry",
    "TrackResult",
    "TrackingError",
    "average_velocity",
    "build_geometry",
    "detect_markers",
    "load_camera_model",
    "track_video",
    "velocity",
]

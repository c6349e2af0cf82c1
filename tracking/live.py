"""Tracking frame by frame as a camera delivers them: a position per frame at once, and
the whole :class:`TrackResult` of :func:`track_video` when filming ends.

Memory stays flat however long the film: only numbers are kept per frame (and the sync
LED's coarse samples of the first ``sync_frames`` frames, within which the excitation
must start).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import TrackingError
from .markers import detect_markers
from .pipeline import _SYSTEMATIC_PX, _finish, _Follower, _outline_in, _target_geometry, _template, build_geometry
from .detect import find_capsule
from .result import TrackResult
from .sync import LedRecorder

_BLOCK_FRAMES = 4096
"""frames stored per block of a live track"""


@dataclass(frozen=True)
class LiveFix:
    """One frame's capsule position as soon as it is tracked.

    ``t_s`` the frame's own timestamp [s, the clock of the frames]; ``x_mm``, ``y_mm``
    from the first frame's position (NaN when lost); ``sigma_x_mm`` the registration's
    uncertainty with the systematic floor (the final result adds the film's scatter);
    ``x_px``, ``y_px`` the image position; ``confidence`` the match's normalised
    correlation. A fix judged good here can still turn out an isolated spike in the final
    result, which sees the frames on both sides.
    """

    frame: int
    t_s: float
    x_mm: float
    y_mm: float
    sigma_x_mm: float
    x_px: float
    y_px: float
    confidence: float
    lost: bool


class LiveTracker:
    """Track the capsule one frame at a time (the options are those of :func:`track_video`).

    ``add(frame, t_s)`` takes a BGR (or, after the first, grey) frame and gives its
    :class:`LiveFix`; the first frame sets the scale, finds the capsule and is the
    position origin. ``result(window)`` gives what :func:`track_video` gives for the same
    frames.
    """

    def __init__(self, *, marker_mm: float = 10.0, dictionary: str = "DICT_4X4_50", mm_per_px: float | None = None,
                 known_length=None, axis_deg: float | None = None, perspective: bool = True, camera_matrix=None,
                 dist_coeffs=None, target: tuple[int, int, float] | None = None,
                 roi: tuple[int, int, int, int] | None = None, sync: bool = True,
                 sync_roi: tuple[int, int, int, int] | None = None, sync_frames: int | None = None,
                 exposure_s: float | None = None, velocity_method: str = "savgol", velocity_window_frames: int = 7,
                 min_confidence: float = 0.6, max_step_px: float | None = None, fps: float | None = None):
        if not 0.0 < min_confidence < 1.0:
            raise TrackingError(f"min_confidence={min_confidence} must be in (0, 1)")
        if not marker_mm > 0:
            raise TrackingError(f"marker_mm={marker_mm} must be > 0")
        self._geometry_options = dict(marker_mm=marker_mm, mm_per_px=mm_per_px, known_length=known_length,
                                      axis_deg=axis_deg, perspective=perspective, camera_matrix=camera_matrix,
                                      dist_coeffs=dist_coeffs, dictionary=dictionary)
        self._target, self._roi, self._min_confidence, self._max_step_px = target, roi, min_confidence, max_step_px
        self._finish_options = dict(fps=fps, exposure_s=exposure_s, velocity_method=velocity_method,
                                    velocity_window_frames=velocity_window_frames)
        self._leds = LedRecorder(sync_roi, sync_frames) if sync else None
        self._follower: _Follower | None = None
        self._blocks: list[np.ndarray] = []
        self._frames = 0
        self.info = None

    @property
    def frames(self) -> int:
        """Frames tracked so far."""
        return self._frames

    def _keep(self, t_s: float, row: tuple[float, float, float, float, float]) -> None:
        """Store a frame's (time [s], x, y, sigma_x, sigma_y [px], confidence) in blocks of
        ``_BLOCK_FRAMES`` rows of float64: 48 bytes a frame however long the run, where
        a tuple of Python floats takes five times that."""
        row_in_block = self._frames % _BLOCK_FRAMES
        if row_in_block == 0:
            self._blocks.append(np.empty((_BLOCK_FRAMES, 6)))
        self._blocks[-1][row_in_block] = (t_s, *row)
        self._frames += 1

    def _track(self) -> np.ndarray:
        """Every frame's stored row so far, (frames, 6)."""
        if not self._blocks:
            return np.empty((0, 6))
        return np.concatenate(self._blocks)[:self._frames]

    def add(self, frame: np.ndarray, t_s: float, first_bgr: np.ndarray | None = None) -> LiveFix:
        """Track one frame taken at ``t_s`` [s]; ``first_bgr`` is the first frame in colour
        when ``frame`` is its grey (luma) plane."""
        if self._follower is None:
            self._begin(frame, first_bgr if first_bgr is not None else frame)
            row = (self._follower.start[0], self._follower.start[1], 0.0, 0.0, 1.0)
        else:
            row = self._follower.follow(frame)
        if self._leds is not None:
            self._leds.add(frame)
        self._keep(float(t_s), row)
        return self._fix(self._frames - 1, float(t_s), row)

    def _begin(self, first: np.ndarray, first_bgr: np.ndarray) -> None:
        if first_bgr is None or first_bgr.ndim != 3 or first_bgr.shape[2] != 3:
            raise TrackingError("frames must be BGR images of shape (h, w, 3)")
        gray = first if first.ndim == 2 else cv2.cvtColor(first, cv2.COLOR_BGR2GRAY)
        options = self._geometry_options
        markers = detect_markers(gray, options["dictionary"])
        if self._target is not None:
            self._geometry = _target_geometry(gray, self._target, options["axis_deg"], options["camera_matrix"],
                                              options["dist_coeffs"])
        else:
            self._geometry = build_geometry(markers, **options)
        roi = self._roi
        outline = find_capsule(first_bgr, list(markers.values())) if roi is None else _outline_in(first_bgr, markers, roi)
        tracker, self._box = _template(gray, outline, roi)
        start = np.array([self._box[0] + tracker.ref[0], self._box[1] + tracker.ref[1]])
        margin = 12 if self._max_step_px is None else int(np.ceil(self._max_step_px)) + 6
        self._follower = _Follower(tracker, start, self._min_confidence, margin)
        self._origin = self._geometry.to_mm(start[None, :])[0]
        self._systematic_mm = _SYSTEMATIC_PX * self._geometry.mm_per_px_at(start)

    def _fix(self, k: int, t_s: float, row: tuple[float, float, float, float, float]) -> LiveFix:
        x_px, y_px, sx, sy, confidence = row
        lost = not np.isfinite(x_px)
        if lost:
            return LiveFix(k, t_s, np.nan, np.nan, np.nan, np.nan, np.nan, float(confidence), True)
        point = np.array([[x_px, y_px]], dtype=np.float64)
        bench = self._geometry.to_mm(point)[0] - self._origin
        sigma = float(self._geometry.axis_sigma_mm(point, np.array([[sx, sy]], dtype=np.float64))[0])
        return LiveFix(k, t_s, float(bench[0]), float(bench[1]), float(np.hypot(sigma, self._systematic_mm)),
                       float(x_px), float(y_px), float(confidence), False)

    def result(self, window: tuple[float, float] | None = None) -> TrackResult:
        """Every frame so far tracked as :func:`track_video` would have: spikes judged with
        both neighbours, time zero at the sync LED, v_avg over ``window`` [s from time zero]."""
        if self._follower is None:
            raise TrackingError("the video has no frames")
        times, xs, ys, sx, sy, conf = self._track().T.copy()
        return _finish(times, xs, ys, sx, sy, conf, self._geometry,
                       self._follower.start, self._leds, self._box, self.info, self._finish_options["fps"],
                       self._finish_options["exposure_s"], window, self._finish_options["velocity_method"],
                       self._finish_options["velocity_window_frames"])

"""``track_video``: a video in, the capsule's displacement and average velocity out."""

from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

from .calibrate import board_homography
from .detect import CapsuleOutline, find_capsule
from .errors import TrackingError
from .geometry import PlaneGeometry
from .kinematics import average_velocity, velocity
from .markers import detect_markers, perspective_fit, similarity_fit
from .registration import TemplateTracker
from .result import TrackResult
from .sync import LedRecorder
from .video import VideoFile, frame_source

METHOD = "inverse-compositional Lucas-Kanade (translation, affine lighting), coarse-to-fine, NCC re-acquisition"
# Floor of the per-frame position uncertainty: systematic errors the residual does not
# see (interpolation, light changing over the capsule as it moves), RMS measured on
# rendered films of known truth.
_SYSTEMATIC_PX = 0.03
# A frame off both neighbours by more than _SPIKE_K frame-to-frame sigmas, and at least
# _SPIKE_FLOOR_PX [px], is a false match (see ``_spikes``).
_SPIKE_K = 8.0
_SPIKE_FLOOR_PX = 2.0


def _marker_axis_deg(markers: dict[int, np.ndarray]) -> float:
    """Coil-axis direction printed on the markers, counter-clockwise from image +x [deg]."""
    h = similarity_fit(markers, 1.0).homography
    return float(np.rad2deg(np.arctan2(-h[0, 1], h[0, 0])))


def build_geometry(markers: dict[int, np.ndarray], marker_mm: float, mm_per_px: float | None = None,
                   known_length=None, axis_deg: float | None = None, perspective: bool = True,
                   camera_matrix=None, dist_coeffs=None, dictionary: str = "DICT_4X4_50") -> PlaneGeometry:
    """The image-to-bench mapping from what is given, else from the markers.

    Precedence of the scale: ``known_length = ((x1, y1), (x2, y2), length_mm)``, then
    ``mm_per_px``, then the markers (a homography from four or more when
    ``perspective``, else their mean edge). The axis: ``axis_deg`` if given, else the
    markers' printed x direction, else image +x.
    """
    probe = PlaneGeometry(np.eye(3), 0.0, camera_matrix, dist_coeffs)
    flat = {i: probe.undistort(c) for i, c in markers.items()}
    if known_length is not None:
        p1, p2, length_mm = known_length
        a, b = probe.undistort(np.array([p1, p2], dtype=np.float64))
        dist = float(np.linalg.norm(b - a))
        if dist <= 0 or not length_mm > 0:
            raise TrackingError(f"known_length: points {p1}, {p2} and length {length_mm} mm do not give a positive scale")
        mm_per_px = length_mm / dist
    if mm_per_px is not None:
        angle = axis_deg if axis_deg is not None else (_marker_axis_deg(flat) if flat else 0.0)
        return PlaneGeometry.similarity(mm_per_px, angle, 0.0, camera_matrix, dist_coeffs, source="given")
    if not flat:
        raise TrackingError(f"no {dictionary} markers found in the first frame and no scale given (--marker-mm needs visible markers; or give mm_per_px / known_length)")
    if perspective and len(flat) >= 4 and axis_deg is None:
        fit = perspective_fit(flat, marker_mm)
        return PlaneGeometry(fit.homography, fit.scale_rel_sigma, camera_matrix, dist_coeffs,
                             source=f"{len(flat)} markers, homography")
    fit = similarity_fit(flat, marker_mm)
    mm = float(np.sqrt(abs(np.linalg.det(fit.homography[:2, :2]))))
    angle = axis_deg if axis_deg is not None else _marker_axis_deg(flat)
    return PlaneGeometry.similarity(mm, angle, fit.scale_rel_sigma, camera_matrix, dist_coeffs,
                                    source=f"{len(flat)} markers")


def _target_geometry(gray: np.ndarray, target, axis_deg: float | None, camera_matrix, dist_coeffs) -> PlaneGeometry:
    """Homography from a chessboard on the bench; its corner order is ambiguous, so the
    forward direction is the board's column direction closest to ``axis_deg`` (image +x
    by default)."""
    try:
        cols, rows, square_mm = target
    except (TypeError, ValueError):
        raise TrackingError(f"target={target!r} must be (cols, rows, square_mm)") from None
    probe = PlaneGeometry(np.eye(3), 0.0, camera_matrix, dist_coeffs)
    h, rms_mm = board_homography(gray, (int(cols), int(rows)), float(square_mm), probe.undistort)
    ends = cv2.perspectiveTransform(np.array([[[0.0, 0.0]], [[1.0, 0.0]]]), np.linalg.inv(h)).reshape(2, 2)
    a = np.deg2rad(axis_deg or 0.0)
    if np.dot(ends[1] - ends[0], [np.cos(a), -np.sin(a)]) < 0:
        h = np.diag([-1.0, -1.0, 1.0]) @ h
    rel = rms_mm / (float(square_mm) * np.sqrt(int(cols) * int(rows)))
    return PlaneGeometry(h, rel, camera_matrix, dist_coeffs, source=f"{int(cols)}x{int(rows)} chessboard")


def _template(first_gray: np.ndarray, outline: CapsuleOutline | None, roi) -> tuple[TemplateTracker, tuple[int, int, int, int]]:
    gray = first_gray.astype(np.float32)
    h, w = gray.shape
    if roi is not None:
        box = tuple(int(v) for v in roi)
        weights = outline.inside_weights(box) if outline is not None else np.ones((box[3], box[2]), np.float32)
        ref = (box[2] / 2.0, box[3] / 2.0) if outline is None else (outline.center[0] - box[0], outline.center[1] - box[1])
    else:
        box = outline.box()
        weights = outline.inside_weights(box)
        ref = (outline.center[0] - box[0], outline.center[1] - box[1])
    x, y, bw, bh = box
    if x < 0 or y < 0 or x + bw > w or y + bh > h or bw < 8 or bh < 8:
        raise TrackingError(f"capsule box {box} (x, y, w, h) must lie inside the {w}x{h} frame and be at least 8x8 px")
    if weights.sum() < 64:
        weights = np.ones_like(weights)
    return TemplateTracker(gray[y:y + bh, x:x + bw], weights, ref), box


def _crop_gray(frame: np.ndarray, cx: float, cy: float, half_w: int, half_h: int) -> tuple[np.ndarray, int, int]:
    """The grey patch around (cx, cy) [px] of a grey or BGR frame (only the patch is
    converted), and its top-left corner."""
    h, w = frame.shape[:2]
    x0, y0 = max(int(cx) - half_w, 0), max(int(cy) - half_h, 0)
    x1, y1 = min(int(cx) + half_w + 1, w), min(int(cy) + half_h + 1, h)
    patch = frame[y0:y1, x0:x1]
    return (patch if patch.ndim == 2 else cv2.cvtColor(patch, cv2.COLOR_BGR2GRAY)), x0, y0


def _spikes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Isolated jumps: a frame off both neighbours the same way by more than
    ``_SPIKE_K`` robust frame-to-frame sigmas (and ``_SPIKE_FLOOR_PX``) while the
    neighbours agree with each other: a false match, not motion."""
    flags = np.zeros(len(x), bool)
    for series in (x, y):
        limit = max(_SPIKE_K * _scatter_sigma(series), _SPIKE_FLOOR_PX)
        left, right = series[1:-1] - series[:-2], series[1:-1] - series[2:]
        with np.errstate(invalid="ignore"):
            spike = (np.sign(left) == np.sign(right)) & (np.minimum(np.abs(left), np.abs(right)) > limit)
            spike &= np.abs(series[2:] - series[:-2]) < 0.5 * np.minimum(np.abs(left), np.abs(right))
        flags[1:-1] |= spike
    return flags


def track_video(
    source,
    *,
    marker_mm: float = 10.0,
    dictionary: str = "DICT_4X4_50",
    mm_per_px: float | None = None,
    known_length=None,
    axis_deg: float | None = None,
    perspective: bool = True,
    camera_matrix=None,
    dist_coeffs=None,
    target: tuple[int, int, float] | None = None,
    roi: tuple[int, int, int, int] | None = None,
    window: tuple[float, float] | None = None,
    sync: bool = True,
    sync_roi: tuple[int, int, int, int] | None = None,
    exposure_s: float | None = None,
    velocity_method: str = "savgol",
    velocity_window_frames: int = 7,
    min_confidence: float = 0.6,
    max_step_px: float | None = None,
    fps: float | None = None,
    progress: Callable[[int, int | None], None] | None = None,
) -> TrackResult:
    """Track the capsule through a video and measure its average velocity (eq. 14).

    ``source``: a video file path, or an iterable of ``(BGR uint8 frame, timestamp_s)``.
    Scale and axis: see :func:`build_geometry` (``marker_mm`` is the black square's edge
    of the ArUco markers of ``dictionary``; ``camera_matrix`` / ``dist_coeffs`` in the
    OpenCV model undo lens distortion). ``roi = (x, y, w, h)`` boxes the capsule in the
    first frame [px] instead of finding it. ``window = (t0, t1)`` [s from time zero]
    is where v_avg is taken (default the whole track after time zero). Time zero is the
    first lighting of the sync LED (``sync``; found automatically or in ``sync_roi``;
    a frame's exposure, default ``1/fps``, is centred on its timestamp), else the first
    frame. A frame whose match has normalised correlation below ``min_confidence``, or
    whose position is an isolated spike, is reported lost rather than guessed.
    ``max_step_px`` widens the per-frame search for fast capsules (default: 12 px
    beyond the predicted step). ``velocity_method`` (``savgol`` or ``central``) and
    ``velocity_window_frames`` choose the per-frame velocity estimator; v_avg itself
    uses positions only. ``fps`` overrides the container's frame rate (for iterators
    it defaults to the median timestamp step).
    ``progress(frames_done, frames_total_or_None)`` is called as frames are read.
    Raises :class:`TrackingError` with the reason for unusable input.
    """
    if not 0.0 < min_confidence < 1.0:
        raise TrackingError(f"min_confidence={min_confidence} must be in (0, 1)")
    if not marker_mm > 0:
        raise TrackingError(f"marker_mm={marker_mm} must be > 0")
    frames, info = frame_source(source, luma=True)
    total = info.frame_count if info is not None else None
    iterator = iter(frames)
    try:
        first, t_first = next(iterator)
    except StopIteration:
        raise TrackingError("the video has no frames") from None
    first_bgr = frames.first_bgr if isinstance(frames, VideoFile) and frames.luma else first
    if first_bgr is None or first_bgr.ndim != 3 or first_bgr.shape[2] != 3:
        raise TrackingError("frames must be BGR images of shape (h, w, 3)")
    first_gray = first if first.ndim == 2 else cv2.cvtColor(first, cv2.COLOR_BGR2GRAY)
    markers = detect_markers(first_gray, dictionary)
    if target is not None:
        geometry = _target_geometry(first_gray, target, axis_deg, camera_matrix, dist_coeffs)
    else:
        geometry = build_geometry(markers, marker_mm, mm_per_px, known_length, axis_deg, perspective,
                                  camera_matrix, dist_coeffs, dictionary)
    outline = find_capsule(first_bgr, list(markers.values())) if roi is None else _outline_in(first_bgr, markers, roi)
    tracker, box = _template(first_gray, outline, roi)
    follower = _Follower(tracker, np.array([box[0] + tracker.ref[0], box[1] + tracker.ref[1]]), min_confidence,
                         12 if max_step_px is None else int(np.ceil(max_step_px)) + 6)
    sparse = _SparseWhileLost(follower)
    leds = LedRecorder(sync_roi) if sync else None
    times, rows = [t_first], [(follower.start[0], follower.start[1], 0.0, 0.0, 1.0)]
    if leds is not None:
        leds.add(first)
    if progress is not None:
        progress(1, total)
    for frame, t in iterator:
        if leds is not None:
            leds.add(frame)
        times.append(t)
        rows.extend(sparse.feed(frame))
        if progress is not None:
            progress(len(times), total)
    rows.extend(sparse.flush())
    xs, ys, sx, sy, conf = (np.array(col, dtype=np.float64) for col in zip(*rows))
    return _finish(np.array(times, dtype=np.float64), xs, ys, sx, sy, conf, geometry, follower.start, leds, box,
                   info, fps, exposure_s, window, velocity_method, velocity_window_frames)


class _Follower:
    """Frame-to-frame search: predict from the last velocity, refine; when the match is
    poor or off, search a wider area; after a loss, search around the last position."""

    def __init__(self, tracker: TemplateTracker, start: np.ndarray, min_confidence: float, margin_px: int):
        self.tracker, self.start, self.min_confidence, self.margin_px = tracker, start, min_confidence, margin_px
        self.last, self.prev, self.lost_run = start.copy(), None, 0

    def _good(self, fix) -> bool:
        return fix is not None and fix.converged and fix.confidence >= self.min_confidence

    def follow(self, frame: np.ndarray) -> tuple[float, float, float, float, float]:
        """(x, y, sigma_x, sigma_y) [px] and confidence in this frame; NaN position when lost."""
        bw, bh = self.tracker.box_size
        step = (self.last - self.prev) if (self.prev is not None and self.lost_run == 0) else np.zeros(2)
        guess = self.last + step
        margin = self.margin_px + int(np.ceil(np.abs(step).max()))
        fix = None
        if self.lost_run == 0:
            crop, ox, oy = _crop_gray(frame, guess[0], guess[1], bw // 2 + margin, bh // 2 + margin)
            fix = self.tracker.locate(crop, guess[0] - ox, guess[1] - oy)
        if not self._good(fix) or np.hypot(fix.x + ox - guess[0], fix.y + oy - guess[1]) > margin:
            reach = 2 * max(bw, bh) if self.lost_run else max(bw, bh) // 2
            crop, ox, oy = _crop_gray(frame, self.last[0], self.last[1], bw // 2 + reach, bh // 2 + reach)
            mx, my, score = self.tracker.search(crop)
            fix = self.tracker.locate(crop, mx, my) if score >= self.min_confidence else None
        if self._good(fix):
            pos = np.array([fix.x + ox, fix.y + oy])
            self.prev, self.last = (self.last if self.lost_run == 0 else None), pos
            self.lost_run = 0
            return pos[0], pos[1], fix.sigma_x, fix.sigma_y, fix.confidence
        self.lost_run += 1
        return _lost_row(0.0 if fix is None else fix.confidence)


def _lost_row(confidence: float = 0.0) -> tuple[float, float, float, float, float]:
    """The row of a frame the capsule was not found in, with the best match's ``confidence``."""
    return np.nan, np.nan, np.nan, np.nan, confidence


_SPARSE_AFTER_FRAMES = 6
"""frames lost in a row after which a film is searched only every _SPARSE_EVERY-th frame"""
_SPARSE_EVERY = 4


class _SparseWhileLost:
    """A film's frames through a :class:`_Follower`, searched sparsely while the capsule
    has been gone for a while (out of view, covered): the whole-area search of a lost
    frame costs several times a tracked one. Frames between searches wait; when a search
    finds the capsule again, the follower is put back as it was before that frame and
    follows every waiting frame, then that one, exactly as if each had been searched.
    A capsule seen only in waiting frames (fewer than ``_SPARSE_EVERY`` in a row) is
    reported lost, as a spike of that length would be."""

    def __init__(self, follower: _Follower):
        self.follower = follower
        self.waiting: list[np.ndarray] = []

    def feed(self, frame: np.ndarray) -> list[tuple[float, float, float, float, float]]:
        """Rows of the frames settled by this one, in order (none while it waits)."""
        follower = self.follower
        if follower.lost_run >= _SPARSE_AFTER_FRAMES and len(self.waiting) < _SPARSE_EVERY - 1:
            self.waiting.append(frame)
            return []
        if not self.waiting:
            return [follower.follow(frame)]
        before = follower.last.copy(), follower.prev, follower.lost_run
        row = follower.follow(frame)
        waiting, self.waiting = self.waiting, []
        if np.isnan(row[0]):
            follower.lost_run += len(waiting)
            return [_lost_row()] * len(waiting) + [row]
        follower.last, follower.prev, follower.lost_run = before
        return [follower.follow(f) for f in [*waiting, frame]]

    def flush(self) -> list[tuple[float, float, float, float, float]]:
        """Rows of the frames still waiting at the end of the film, each searched."""
        waiting, self.waiting = self.waiting, []
        return [self.follower.follow(f) for f in waiting]


def _outline_in(first: np.ndarray, markers, roi) -> CapsuleOutline | None:
    try:
        return find_capsule(first, list(markers.values()), roi)
    except TrackingError:
        return None


def _finish(times, xs, ys, sx, sy, conf, geometry: PlaneGeometry, start, leds, box, info, fps, exposure_s,
            window, velocity_method, velocity_window_frames) -> TrackResult:
    warnings = list(info.warnings) if info is not None else []
    frame_rate = fps or (info.fps if info is not None else None)
    if frame_rate is None:
        steps = np.diff(times)
        frame_rate = 1.0 / float(np.median(steps)) if steps.size else 1.0
    spikes = _spikes(xs, ys)
    lost = ~np.isfinite(xs) | spikes
    if np.count_nonzero(~lost) < 2:
        raise TrackingError(f"fewer than two tracked frames: no average velocity ({times.size} frames, "
                            f"{np.count_nonzero(~np.isfinite(xs))} lost by the tracker, "
                            f"{np.count_nonzero(spikes & np.isfinite(xs))} rejected as spikes)")
    xs, ys = np.where(lost, np.nan, xs), np.where(lost, np.nan, ys)
    bench = geometry.to_mm(np.stack([xs, ys], axis=1))
    origin = geometry.to_mm(start[None, :])[0]
    x_mm, y_mm = bench[:, 0] - origin[0], bench[:, 1] - origin[1]
    sigma_lk = geometry.axis_sigma_mm(np.stack([xs, ys], axis=1), np.stack([sx, sy], axis=1))
    systematic = _SYSTEMATIC_PX * geometry.mm_per_px_at(start)
    sigma_x = np.sqrt(sigma_lk**2 + _scatter_sigma(x_mm) ** 2 + systematic**2)
    sigma_x[0] = 0.0
    exposure = exposure_s if exposure_s is not None else 1.0 / frame_rate
    sync_time = None
    if leds is not None:
        path = np.stack([xs, ys], axis=1)[~lost]
        bw, bh = box[2], box[3]
        boxes = [(float(p[0] - bw / 2), float(p[1] - bh / 2), float(bw), float(bh)) for p in path[:: max(1, len(path) // 200)]]
        boxes.append(tuple(float(v) for v in box))
        event = leds.first_pulse(times, exposure, boxes)
        sync_time = None if event is None else event.t_s
        if event is None:
            warnings.append("no sync LED lit up: time zero is the first frame")
    zero = sync_time if sync_time is not None else float(times[0])
    t_rel = times - zero
    good = ~lost
    if window is None:
        t0 = max(0.0, float(t_rel[good][0])) if sync_time is not None else float(t_rel[good][0])
        window = (t0, float(t_rel[good][-1]))
    avg = average_velocity(t_rel, x_mm, sigma_x, float(window[0]), float(window[1]), geometry.scale_rel_sigma)
    vel = velocity(t_rel, x_mm, velocity_method, velocity_window_frames)
    return TrackResult(
        t_s=t_rel, frame_time_s=times, x_px=xs, y_px=ys, x_mm=x_mm, y_mm=y_mm, sigma_x_mm=sigma_x,
        confidence=conf, lost=lost, velocity_mm_s=vel, v_avg_mm_s=avg.value, v_avg_sigma_mm_s=avg.sigma,
        window_s=(avg.t0, avg.t1), mm_per_px=geometry.mm_per_px_at(start), scale_rel_sigma=geometry.scale_rel_sigma,
        scale_source=geometry.source, fps=float(frame_rate), sync_time_s=sync_time, method=METHOD, warnings=warnings,
    )


def _scatter_sigma(x: np.ndarray) -> float:
    """Frame-to-frame position noise from second differences (robust; smooth motion cancels)."""
    d2 = x[2:] - 2 * x[1:-1] + x[:-2]
    d2 = d2[np.isfinite(d2)]
    if d2.size < 5:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))

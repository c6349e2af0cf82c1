"""ArUco markers of known size: scale, coil-axis direction and the bench-plane homography."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import TrackingError


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined OpenCV ArUco dictionary called ``name`` (e.g. ``DICT_4X4_50``)."""
    code = getattr(cv2.aruco, name, None) if name.startswith("DICT_") else None
    if not isinstance(code, int):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        raise TrackingError(f"dictionary={name!r} is not an OpenCV ArUco dictionary; one of {', '.join(known)}")
    return cv2.aruco.getPredefinedDictionary(code)


def detect_markers(gray: np.ndarray, dictionary: str = "DICT_4X4_50") -> dict[int, np.ndarray]:
    """Marker id -> its four corners (4, 2) [px], sub-pixel refined, OpenCV corner order."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMinAccuracy = 0.005
    params.cornerRefinementMaxIterations = 60
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), params)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return {}
    image = gray.astype(np.float32)
    return {int(i): refine_corners(image, c.reshape(4, 2).astype(np.float64)) for i, c in zip(ids.ravel(), corners)}


def refine_corners(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Corners as intersections of the four border lines, each fitted to sub-pixel edge
    points (mid-level crossings of profiles across the edge).

    Corner detectors are biased inward at the convex corners of a blurred square (the
    marker looks smaller than it is); straight edges are not.
    """
    side = float(np.mean(_sides(corners)))
    span = max(3.0, 0.05 * side)
    offsets = np.linspace(-span, span, int(8 * span) + 1)
    along = np.linspace(0.2, 0.8, 24)
    lines = []
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([d[1], -d[0]])
        base = a + along[:, None] * (b - a)
        pts = base[:, None, :] + offsets[None, :, None] * n
        prof = cv2.remap(gray, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
        k = max(2, len(offsets) // 6)
        dark, light = prof[:, :k].mean(axis=1, keepdims=True), prof[:, -k:].mean(axis=1, keepdims=True)
        level = (prof - dark) / np.maximum(light - dark, 1e-6)
        edge_pts = _mid_crossings(level, base, offsets, n)
        if len(edge_pts) < 6:
            return corners
        lines.append(cv2.fitLine(edge_pts.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel().astype(np.float64))
    out = np.empty((4, 2))
    for i in range(4):
        (vx1, vy1, x1, y1), (vx2, vy2, x2, y2) = lines[i - 1], lines[i]
        m = np.array([[vx1, -vx2], [vy1, -vy2]])
        if abs(np.linalg.det(m)) < 1e-9:
            return corners
        s1, _ = np.linalg.solve(m, [x2 - x1, y2 - y1])
        out[i] = (x1 + s1 * vx1, y1 + s1 * vy1)
    return out


def _mid_crossings(level: np.ndarray, base: np.ndarray, offsets: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Where each profile (row of ``level``, 0 dark .. 1 light, sampled at ``offsets``
    along ``normal`` from its ``base`` point) first crosses 0.5, linearly interpolated;
    profiles that never cross, or fall back by more than 0.05 around the crossing
    (noise, a neighbouring edge), are left out. Points (N, 2) [px]."""
    rows = np.arange(len(level))
    j = np.argmax(level >= 0.5, axis=1)
    steps = np.diff(level, axis=1)
    cols = np.arange(steps.shape[1])
    window = (cols >= np.maximum(j - 2, 0)[:, None]) & (cols <= np.minimum(j + 2, level.shape[1])[:, None] - 2)
    keep = (j > 0) & ~np.any(window & (steps <= -0.05), axis=1)
    rows, j = rows[keep], j[keep]
    before, after = level[rows, j - 1], level[rows, j]
    f = (0.5 - before) / (after - before)
    shift = offsets[j - 1] + f * (offsets[j] - offsets[j - 1])
    return base[rows] + shift[:, None] * normal


@dataclass(frozen=True)
class MarkerFit:
    """What the markers say about the bench plane.

    ``homography`` maps undistorted image pixels to bench mm with x along the markers'
    printed x direction (the coil axis). ``scale_rel_sigma`` is the relative standard
    uncertainty of the scale; ``residual_px`` the RMS misfit of the marker corners.
    """

    homography: np.ndarray
    scale_rel_sigma: float
    residual_px: float
    perspective: bool
    ids: tuple[int, ...]


def _sides(c: np.ndarray) -> np.ndarray:
    return np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)


def _edge_angle(c: np.ndarray) -> float:
    """Direction of the marker's printed +x in the picture (top and bottom edges) [rad]."""
    d = (c[1] - c[0]) + (c[2] - c[3])
    return float(np.arctan2(d[1], d[0]))


def similarity_fit(markers: dict[int, np.ndarray], marker_mm: float) -> MarkerFit:
    """Scale (mean edge length) and axis (mean edge direction) of a plane seen square-on."""
    sides = np.concatenate([_sides(c) for c in markers.values()])
    px_per_mm = float(sides.mean()) / marker_mm
    angles = np.array([_edge_angle(c) for c in markers.values()])
    angle = float(np.arctan2(np.sin(angles).mean(), np.cos(angles).mean()))
    ca, sa = np.cos(angle), np.sin(angle)
    h = np.array([[ca, sa, 0.0], [-sa, ca, 0.0], [0.0, 0.0, px_per_mm]]) / px_per_mm
    h[2, 2] = 1.0
    spread = float(sides.std(ddof=1)) if sides.size > 1 else float(sides.mean()) * 0.01
    rel = spread / float(sides.mean()) / np.sqrt(sides.size)
    ideal = _square(marker_mm)
    stacked = np.stack(list(markers.values()))
    misfit = _procrustes(_apply(h, stacked.reshape(-1, 2)).reshape(stacked.shape), ideal)[1]
    residual = float(np.sqrt(np.mean(np.sum(misfit**2, axis=-1)))) * px_per_mm
    return MarkerFit(h, rel, residual, False, tuple(sorted(markers)))


def _square(size: float) -> np.ndarray:
    half = size / 2.0
    return np.array([[-half, -half], [half, -half], [half, half], [-half, half]])


def _apply(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return cv2.perspectiveTransform(pts.reshape(-1, 1, 2), h).reshape(-1, 2)


def _procrustes(points: np.ndarray, ideal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best rotation of ``ideal`` (4, 2) onto each of ``points`` (..., 4, 2), same scale:
    angles (...) and residuals (..., 4, 2)."""
    p = points - points.mean(axis=-2, keepdims=True)
    cross = np.sum(ideal[:, 0] * p[..., 1] - ideal[:, 1] * p[..., 0], axis=-1)
    dot = np.sum(ideal * p, axis=(-2, -1))
    theta = np.arctan2(cross, dot)
    c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
    fitted = np.stack([ideal[:, 0] * c - ideal[:, 1] * s, ideal[:, 0] * s + ideal[:, 1] * c], axis=-1)
    return theta, p - fitted


def perspective_fit(markers: dict[int, np.ndarray], marker_mm: float) -> MarkerFit:
    """Homography of the bench plane from four or more markers of known size.

    No layout of the markers is needed: the homography is the one under which every
    marker becomes a square of edge ``marker_mm`` (least squares over all corners,
    each marker's position and rotation free). Bench x is the markers' mean printed x.
    """
    if len(markers) < 4:
        raise TrackingError(f"perspective correction needs at least 4 markers, found {len(markers)}")
    ideal = _square(marker_mm)
    ids = sorted(markers)
    corners = np.stack([markers[i] for i in ids])
    flat = corners.reshape(-1, 2)
    h0 = cv2.getPerspectiveTransform(corners[0].astype(np.float32), ideal.astype(np.float32))
    scale = np.sqrt(abs(np.linalg.det(h0[:2, :2])))
    center = flat.mean(axis=0)
    norm = np.array([[1 / 100.0, 0, -center[0] / 100.0], [0, 1 / 100.0, -center[1] / 100.0], [0, 0, 1]])
    g0 = h0 @ np.linalg.inv(norm)
    g0 = g0 / g0[2, 2]

    def residuals(p: np.ndarray) -> np.ndarray:
        g = np.append(p, 1.0).reshape(3, 3)
        h = g @ norm
        return _procrustes(_apply(h, flat).reshape(corners.shape), ideal)[1].ravel()

    x, fun = levenberg_marquardt(residuals, g0.ravel()[:8])
    h = np.append(x, 1.0).reshape(3, 3) @ norm
    angles = _procrustes(_apply(h, flat).reshape(corners.shape), ideal)[0]
    angle = float(np.arctan2(np.mean(np.sin(angles)), np.mean(np.cos(angles))))
    ca, sa = np.cos(angle), np.sin(angle)
    h = np.array([[ca, sa, 0.0], [-sa, ca, 0.0], [0.0, 0.0, 1.0]]) @ h
    n_corners = 4 * len(corners)
    dof = max(2 * n_corners - 8 - 3 * len(corners) + 3, 1)
    sigma_mm = float(np.sqrt(np.sum(fun**2) / dof))
    rel = np.sqrt(2.0) * sigma_mm / (marker_mm * np.sqrt(n_corners))
    rms_mm = float(np.sqrt(np.mean(fun**2) * 2.0))
    return MarkerFit(h / h[2, 2], float(rel), rms_mm * scale, True, tuple(ids))


def levenberg_marquardt(residuals, x0: np.ndarray, max_iterations: int = 200,
                        rtol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of ``residuals(x)`` from ``x0`` by Levenberg-Marquardt with
    Marquardt's diagonal scaling and a central-difference Jacobian: the minimiser and
    its residuals. For the few parameters of a plane fit; SciPy's ``least_squares``
    does the same, but importing ``scipy.optimize`` is a second of the ``track``
    command's start-up. Stops when a step lowers the sum of squares by less than
    ``rtol`` of it, or no step lowers it."""
    x = np.asarray(x0, dtype=np.float64).copy()
    r = residuals(x)
    cost = float(r @ r)
    damping = 1e-3
    for _ in range(max_iterations):
        if cost == 0.0:
            break
        jac = _central_jacobian(residuals, x)
        normal, gradient = jac.T @ jac, jac.T @ r
        scale = np.maximum(np.diag(normal), 1e-30)
        while damping < 1e12:
            step = np.linalg.solve(normal + damping * np.diag(scale), -gradient)
            trial = residuals(x + step)
            trial_cost = float(trial @ trial)
            if trial_cost < cost:
                break
            damping *= 10.0
        else:
            break
        x, r, gained, cost = x + step, trial, cost - trial_cost, trial_cost
        damping = max(damping / 10.0, 1e-12)
        if gained <= rtol * cost:
            break
    return x, r


def _central_jacobian(residuals, x: np.ndarray) -> np.ndarray:
    """d residuals / d x by central differences, steps of the cube root of the
    machine epsilon relative to each parameter."""
    steps = np.cbrt(np.finfo(np.float64).eps) * np.maximum(np.abs(x), 1.0)
    columns = []
    for i, h in enumerate(steps):
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        columns.append((residuals(up) - residuals(down)) / (2.0 * h))
    return np.stack(columns, axis=1)

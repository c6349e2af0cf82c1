"""Sub-pixel registration methods compared on rendered 1280x720 films: RMS error and time.

Same film, same template box from the first frame, same search window: our
Lucas-Kanade (masked to the capsule, and unmasked), ``cv2.matchTemplate`` with a
parabolic peak fit, ``cv2.phaseCorrelate`` with a Hanning window and
``cv2.findTransformECC`` (translation). Errors are displacement errors against the
renderer's truth [px]; times are per frame, registration only.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory, write_video
from tracking.detect import find_capsule
from tracking.markers import detect_markers
from tracking.registration import TemplateTracker, _parabola

_MARGIN_PX = 14
FILMS = {
    "clean": dict(exposure_s=0.0),
    "noise+blur+flicker+MJPG": dict(noise_sigma=4.0, flicker_amplitude=0.08),
}


def _film(path: Path, settings: dict, seconds: float):
    camera = SyntheticCamera(CameraConfig(**settings))
    t = np.linspace(0.0, seconds + 1.0, 2001)
    written = write_video(camera, Trajectory(t, 5e-3 * t), path, duration_s=seconds, quality=90)
    cap = cv2.VideoCapture(str(written.path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    return frames, np.array([[r.x_px, r.y_px] for r in written.truth])


def _methods(first: np.ndarray):
    gray0 = cv2.cvtColor(first, cv2.COLOR_BGR2GRAY)
    outline = find_capsule(first, list(detect_markers(gray0).values()))
    box = outline.box()
    bx, by, bw, bh = box
    template = gray0[by:by + bh, bx:bx + bw].astype(np.float32)
    ref = (outline.center[0] - bx, outline.center[1] - by)
    weights = outline.inside_weights(box)
    masked = TemplateTracker(template, weights, ref)
    unmasked = TemplateTracker(template, np.ones_like(weights), ref)
    window = cv2.createHanningWindow((bw, bh), cv2.CV_32F)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)

    def lk(tracker):
        return lambda crop, x, y: (lambda f: (f.x, f.y))(tracker.locate(crop, x, y))

    def match(crop, x, y):
        scores = cv2.matchTemplate(crop, template, cv2.TM_CCOEFF_NORMED)
        _, _, _, (i, j) = cv2.minMaxLoc(scores)
        return i + _parabola(scores[j, i - 1:i + 2]) + ref[0], j + _parabola(scores[j - 1:j + 2, i]) + ref[1]

    def phase(crop, x, y):
        ix, iy = int(round(x - ref[0])), int(round(y - ref[1]))
        (dx, dy), _ = cv2.phaseCorrelate(template, crop[iy:iy + bh, ix:ix + bw], window)
        return ix + ref[0] + dx, iy + ref[1] + dy

    def ecc(crop, x, y):
        warp = np.array([[1, 0, round(x - ref[0])], [0, 1, round(y - ref[1])]], np.float32)
        _, warp = cv2.findTransformECC(template, crop, warp, cv2.MOTION_TRANSLATION, criteria, None, 1)
        return warp[0, 2] + ref[0], warp[1, 2] + ref[1]

    methods = {
        "Lucas-Kanade, capsule mask (used)": lk(masked),
        "Lucas-Kanade, whole box": lk(unmasked),
        "matchTemplate + parabola": match,
        "phase correlation, Hanning": phase,
        "ECC translation": ecc,
    }
    return methods, np.array(outline.center), ref, (bw, bh)


def _run(method, frames, start, ref, size, truth) -> tuple[float, float]:
    bw, bh = size
    positions, spent = [start], 0.0
    for frame in frames[1:]:
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.float32)
        p = positions[-1]
        x0, y0 = int(p[0] - ref[0]) - _MARGIN_PX, int(p[1] - ref[1]) - _MARGIN_PX
        crop = gray[y0:y0 + bh + 2 * _MARGIN_PX, x0:x0 + bw + 2 * _MARGIN_PX]
        t0 = time.perf_counter()
        x, y = method(crop, p[0] - x0, p[1] - y0)
        spent += time.perf_counter() - t0
        positions.append(np.array([x + x0, y + y0]))
    pos = np.array(positions)
    err = (pos - pos[0]) - (truth - truth[0])
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1)))), spent / len(frames)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bench.benchmarks tracking_methods", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.5, help="film length [s] (default 1.5)")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        for k, (name, settings) in enumerate(FILMS.items()):
            frames, truth = _film(Path(tmp) / f"film{k}.avi", settings, args.seconds)
            methods, start, ref, size = _methods(frames[0])
            print(f"{name} (1280x720, 60 fps, 5 mm/s, {len(frames)} frames)")
            for label, method in methods.items():
                rms, per_frame = _run(method, frames, start, ref, size, truth)
                print(f"  {label:36s} RMS {rms:.4f} px   {per_frame * 1e3:6.3f} ms/frame")
    return 0

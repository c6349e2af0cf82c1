"""``capsule-rig track VIDEO``: capsule displacement and average velocity from a video."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def _box(text: str) -> tuple[int, int, int, int]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--roi {text!r} must be x,y,w,h in integer pixels") from None
    if len(values) != 4 or values[2] <= 0 or values[3] <= 0 or min(values[:2]) < 0:
        raise argparse.ArgumentTypeError(f"--roi {text!r} must be x,y,w,h with x,y >= 0 and w,h > 0 [px]")
    return values


def _window(text: str) -> tuple[float, float]:
    try:
        t0, t1 = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--window {text!r} must be t0:t1 in seconds") from None
    if not t1 > t0:
        raise argparse.ArgumentTypeError(f"--window {text!r} needs t1 > t0 [s]")
    return t0, t1


def _positive(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} {text!r} is not a number") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{name} {value} must be > 0")
        return value

    return parse


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``track`` to the command parser."""
    p = commands.add_parser(
        "track",
        help="track the capsule in a video: displacement in mm and average velocity (eq. 14)",
        description="Track the capsule in a video file: scale from ArUco markers (or --mm-per-px), "
        "time zero from the sync LED, per-frame position with confidence, v_avg over a window.",
    )
    p.add_argument("video", help="video file (any format OpenCV reads)")
    p.add_argument("--marker-mm", type=_positive("--marker-mm"), default=10.0, help="edge of the ArUco markers' black square [mm] (default 10)")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="OpenCV ArUco dictionary of the markers (default DICT_4X4_50)")
    p.add_argument("--mm-per-px", type=_positive("--mm-per-px"), help="known scale [mm/px] instead of markers")
    p.add_argument("--axis-deg", type=float, help="coil axis direction, counter-clockwise from image +x [deg] (default: from the markers)")
    p.add_argument("--no-perspective", action="store_true", help="uniform scale even with four markers (no homography)")
    p.add_argument("--camera-model", help="JSON with camera_matrix and dist_coeffs (OpenCV calibration) to undo lens distortion")
    p.add_argument("--roi", type=_box, help="capsule box in the first frame x,y,w,h [px] (default: found automatically)")
    p.add_argument("--window", type=_window, help="v_avg window t0:t1 [s from the first sync pulse]")
    p.add_argument("--velocity", choices=("savgol", "central"), default="savgol", help="per-frame velocity estimator")
    p.add_argument("--min-confidence", type=float, default=0.6, help="normalised correlation below which a frame is lost (0..1)")
    p.add_argument("--out", required=True, help="CSV file to write (t [s], x, y [mm], confidence, sigma_x [mm], lost)")
    p.add_argument("--plot", help="image of displacement and velocity to write (PNG, SVG, PDF)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the results")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Track, write the CSV (and plot), print the figures; 2 on bad input."""
    from tqdm import tqdm

    from tracking import TrackingError, load_camera_model, track_video

    bar = tqdm(unit="frame", file=sys.stderr, disable=args.json or not sys.stderr.isatty(), leave=False)

    def progress(done: int, total: int | None) -> None:
        if total and bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    try:
        if not 0.0 < args.min_confidence < 1.0:
            raise TrackingError(f"--min-confidence {args.min_confidence} must be in (0, 1)")
        camera_matrix, dist_coeffs = load_camera_model(args.camera_model) if args.camera_model else (None, None)
        result = track_video(
            args.video, camera_matrix=camera_matrix, dist_coeffs=dist_coeffs, marker_mm=args.marker_mm, dictionary=args.dictionary, mm_per_px=args.mm_per_px,
            axis_deg=args.axis_deg, perspective=not args.no_perspective, roi=args.roi, window=args.window,
            velocity_method=args.velocity, min_confidence=args.min_confidence, progress=progress,
        )
        result.to_csv(args.out)
        if args.plot:
            result.plot(args.plot)
    except (TrackingError, OSError) as exc:
        bar.close()
        print(f"capsule-rig track: error: {exc}", file=sys.stderr)
        return 2
    bar.close()
    summary = result.summary()
    if args.json:
        print(json.dumps(summary, allow_nan=False, default=_plain))
    else:
        print(f"v_avg = {result.v_avg_mm_s:.4f} ± {result.v_avg_sigma_mm_s:.4f} mm/s over "
              f"{result.window_s[0]:.3f}:{result.window_s[1]:.3f} s")
        print(f"scale = {result.mm_per_px:.6f} mm/px ({result.scale_source}, ±{100 * result.scale_rel_sigma:.3f} %)")
        print(f"frames = {result.frames}, lost = {result.frames_lost}"
              + ("" if result.sync_time_s is None else f", sync at {result.sync_time_s:.4f} s"))
        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)
    return 0


def _plain(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
